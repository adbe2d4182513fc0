"""The embedded VLM's failure model: quality-dependent overconfidence and confident misreadings.

`reading` turns the perception q of one attribute into the reading r an answer is written
from (package docstring, "Failure model"); a lapse is drawn from a generator seeded by what
the request asks (`lapse_rng`), so the same question is always misread the same way. A
persistent misreading (`persistent`) is keyed by the object's fingerprint instead, so it
comes back in most views of that object.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

from vlmsearch.vlm.base import AttributeQuery, VLMRequest
from vlmsearch.vlm.embedded.config import PerceptionConfig
from vlmsearch.vlm.embedded.perception import family_of, tempered
from vlmsearch.vlm.embedded.persistent import persistent_shift

__all__ = [
    "lapse_rng",
    "reading",
]


def degradation(quality: float, cfg: PerceptionConfig) -> float:
    """d in [0, 1]: 0 at or above `cfg.quality_sharp`, 1 at or below `cfg.quality_degraded`."""
    span = cfg.quality_sharp - cfg.quality_degraded
    if span <= 0.0:
        return 0.0 if quality >= cfg.quality_sharp else 1.0
    return min(max((cfg.quality_sharp - quality) / span, 0.0), 1.0)


def lapse_probability(quality: float, family: str | None, cfg: PerceptionConfig) -> float:
    """Probability that the answer about an attribute of `family` is a misreading."""
    d = degradation(quality, cfg)
    base = cfg.lapse_sharp + (cfg.lapse_degraded - cfg.lapse_sharp) * d**cfg.lapse_exponent
    scale = dict(cfg.lapse_family_scale).get(family or "", 1.0)
    return min(max(base * scale, 0.0), 1.0)


def misread(p: np.ndarray, u_value: float, u_doubt: float, cfg: PerceptionConfig) -> np.ndarray:
    """The confident misreading of p: another value v gets c = 1 - doubt, the rest ~ p.

    v is not p's argmax; it is drawn (by `u_value` in [0, 1)) from a mixture of p over the
    other values (share `cfg.lapse_plausible_share`) and the uniform distribution; doubt is
    log-uniform in `cfg.lapse_doubt_range` (by `u_doubt`) and shared by the other values in
    proportion to p.
    """
    k = p.size
    if k < 2:
        return p
    top = int(np.argmax(p))
    others = np.array([i for i in range(k) if i != top])
    w = p[others]
    tot = float(w.sum())
    plausible = w / tot if tot > 0.0 else np.full(k - 1, 1.0 / (k - 1))
    share = cfg.lapse_plausible_share
    pick = share * plausible + (1.0 - share) / (k - 1)
    cdf = np.cumsum(pick)
    v = int(others[min(int(np.searchsorted(cdf, u_value * cdf[-1], side="right")), k - 2)])
    return confident_reading(p, v, u_doubt, cfg)


def confident_reading(p: np.ndarray, v: int, u_doubt: float, cfg: PerceptionConfig) -> np.ndarray:
    """A confident reading of value `v`: c = 1 - doubt on v, the doubt spread over the rest ~ p.

    doubt is log-uniform in `cfg.lapse_doubt_range` (by `u_doubt` in [0, 1)); the shape of
    every misreading, lapse (`misread`) or persistent.
    """
    k = p.size
    lo, hi = cfg.lapse_doubt_range
    doubt = math.exp(math.log(lo) + u_doubt * (math.log(hi) - math.log(lo)))
    rest = p.astype(np.float64).copy()
    rest[v] = 0.0
    rs = float(rest.sum())
    if rs > 0.0:
        rest /= rs
    else:
        rest = np.full(k, 1.0 / (k - 1))
        rest[v] = 0.0
    out = doubt * rest
    out[v] = 1.0 - doubt
    return out


def lapse_rng(request: VLMRequest, fmt: str, attribute: AttributeQuery) -> np.random.Generator:
    """The generator of one attribute's lapse draws in one request.

    Keyed by the image, the system prompt, the answer format, the attribute's name and
    value *set* (not their order) and the request seed, so the same question is misread
    the same way whatever its wording, value order, JSON schema or decoding parameters
    (n, temperature, logprobs, max_tokens), while another seed or image draws anew.
    """
    h = hashlib.sha256(b"lapse\x00")
    # the image's shape, dtype and bytes, in the stream (not a digest of them): these bytes
    # seed every lapse ever drawn, so they must not change
    img = np.ascontiguousarray(request.image)
    h.update(repr((img.shape, str(img.dtype))).encode())
    h.update(img.tobytes())
    values = sorted(v.strip().lower() for v in attribute.values)
    for part in (
        request.system_prompt,
        fmt,
        attribute.name.strip().lower(),
        "\x01".join(values),
        repr(request.sampling.seed),
    ):
        h.update(b"\x00")
        h.update(part.encode("utf-8"))
    return np.random.default_rng(np.frombuffer(h.digest(), dtype=np.uint32))


def reading(
    q: np.ndarray,
    attribute: AttributeQuery,
    quality: float,
    request: VLMRequest,
    fmt: str,
    cfg: PerceptionConfig,
    fingerprint: str | None = None,
) -> np.ndarray:
    """The reading r of one attribute: perception `q` through the failure model.

    Sharpened by the quality-dependent overconfidence (r = softmax(g log q), g = 1 +
    `cfg.overconfidence` * d). Then, if the object's `fingerprint` (`persistent.fingerprint`,
    None: none) and the attribute form a persistently misread pair (`persistent_shift` k),
    with probability `cfg.persistence` the reading is the confident reading of the value k
    places after r's argmax (sorted value order); otherwise, with the lapse probability of
    the measured `quality`, a confident misreading (`misread`). Both draw from
    `lapse_rng(request, fmt, attribute)`: three numbers for the lapse, then two for the
    persistent misreading only when the pair has one (so without it nothing changes).
    """
    gain = 1.0 + cfg.overconfidence * degradation(quality, cfg)
    if gain != 1.0:
        q = tempered(q, 1.0 / gain)
    p_lapse = lapse_probability(quality, family_of(attribute.values), cfg)
    shift = persistent_shift(fingerprint, attribute, cfg)
    if p_lapse > 0.0 or shift is not None:
        # lapse? which value? how sure? (then: persistent misreading this time? how sure?)
        u = lapse_rng(request, fmt, attribute).random(3 if shift is None else 5)
        # misread in a canonical (sorted) value order: the answer to a permuted value list
        # is the permuted answer
        order = np.argsort([v.strip().lower() for v in attribute.values], kind="stable")
        if shift is not None and u[3] < cfg.persistence:
            q = q.copy()
            seen = int(np.argmax(q[order]))
            q[order] = confident_reading(q[order], (seen + shift) % q.size, float(u[4]), cfg)
        elif u[0] < p_lapse:
            q = q.copy()
            q[order] = misread(q[order], float(u[1]), float(u[2]), cfg)
    return q
