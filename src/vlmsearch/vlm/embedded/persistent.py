"""The embedded VLM's persistent misreadings: an object fingerprint read from the pixels, and
which (fingerprint, attribute) pairs the model misreads the same way in most views.

A chat VLM's errors are not redrawn per look: some objects it keeps misreading. The model
recognises "the same object" only by what it sees: `fingerprint` combines the colour and
shape words it reads with the object's measured hue offset from that colour's reference
hue, quantized (so two views of one object agree, two objects of one kind usually differ).
A digest of (fingerprint, attribute) decides, once and for all, whether the pair is misread
and as which value (`persistent_shift`); `failure.reading` applies it per request with
probability `persistence`. Nothing here sees the scenario: the only input is the `Percept`.
"""

from __future__ import annotations

import hashlib
import math

from vlmsearch.vlm.base import AttributeQuery
from vlmsearch.vlm.embedded.config import PerceptionConfig
from vlmsearch.vlm.embedded.perception import COLOR_HUE_DEG, Percept, family_of

__all__: list[str] = []

_TWO64 = float(2**64)


def persistent_rate_of(family: str | None, cfg: PerceptionConfig) -> float:
    """Share of objects whose attribute of `family` is persistently misread.

    `cfg.persistent_rate` times the family's lapse scale (`cfg.lapse_family_scale`: colour,
    the cue blur leaves intact, is misread least, persistently as in lapses).
    """
    scale = dict(cfg.lapse_family_scale).get(family or "", 1.0)
    return min(max(cfg.persistent_rate * scale, 0.0), 1.0)


def _top(logits: dict[str, float] | None) -> str | None:
    return max(logits, key=lambda w: logits[w]) if logits else None


def fingerprint(percept: Percept, cfg: PerceptionConfig) -> str | None:
    """The object's fingerprint, e.g. ``"red/circle/+3"``, or None when no object was seen.

    The coarse percept - the colour word and the shape word with the largest
    log-likelihoods (over every built-in word the model knows, whatever a request asks or a
    vocabulary file taught) - and the
    fine one: the measured hue (`Percept.evidence["hue_deg"]`, the summed chroma's
    direction) minus the colour word's reference hue (`COLOR_HUE_DEG`), wrapped to
    [-180, 180) and rounded to a multiple of `cfg.fingerprint_hue_step` (bin 0 centred on
    the reference). Hue survives blur, pose, pattern phase and camera noise, and the shape
    word all but the strongest blur, so the fingerprint is stable across views; texture,
    which blur wipes out first, is left out.
    """
    hue = percept.evidence.get("hue_deg")
    # the built-in colour words only: a fingerprint must not depend on which vocabulary
    # files this process has loaded (it is a stable key of the object, not a colour answer)
    colours = percept.logits.get("color", {})
    colour = _top({c: colours[c] for c in COLOR_HUE_DEG if c in colours})
    # a 3D crop's percept has no shape; its kind word plays that part (`perception3d`)
    shape = _top(dict(percept.logits.get("shape", percept.logits.get("kind", {}))))
    if not percept.found or colour is None or hue is None or not math.isfinite(float(hue)):
        return None
    offset = (float(hue) - COLOR_HUE_DEG[colour] + 180.0) % 360.0 - 180.0
    step = cfg.fingerprint_hue_step
    fine = f"{math.floor(offset / step + 0.5):+d}" if step > 0.0 else ""
    return f"{colour}/{shape}/{fine}"


def persistent_shift(
    fp: str | None, attribute: AttributeQuery, cfg: PerceptionConfig
) -> int | None:
    """How far (1 .. K-1) the pair's persistent misreading lies from the value seen, or None.

    A SHA-256 digest of the fingerprint, the attribute's name and its value *set* gives two
    uniform numbers: the pair is persistently misread when the first is below
    `persistent_rate_of(family, cfg)` (so the pairs misread at a lower rate are among those
    at a higher one), and the second picks the shift k: the misreading is the value k
    places after the perceived one in the sorted value order. Stable for the pair,
    whatever the request.
    """
    k = len(attribute.values)
    if fp is None or cfg.persistent_rate <= 0.0 or k < 2:
        return None
    rate = persistent_rate_of(family_of(attribute.values), cfg)
    h = hashlib.sha256(b"persistent\x00")
    values = sorted(v.strip().lower() for v in attribute.values)
    for part in (fp, attribute.name.strip().lower(), "\x01".join(values)):
        h.update(part.encode("utf-8"))
        h.update(b"\x00")
    digest = h.digest()
    if int.from_bytes(digest[:8], "little") / _TWO64 >= rate:
        return None
    return 1 + int.from_bytes(digest[8:16], "little") % (k - 1)
