"""The embedded VLM's constants: perception, answer quirks and failure model, and its profiles.

Every number the model uses is a field of `PerceptionConfig` (documented there and in the
package docstring); `PROFILES` names the two sets of values and `PROFILE_MODELS` the model
name each reports (and caches answers under).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__: list[str] = []


@dataclass(frozen=True)
class PerceptionConfig:
    """Constants of the embedded perception model, its answer quirks and its failure model.

    The perception constants (colour ... `unknown_value_penalty`) shape the perception
    distribution q (`EmbeddedVLM.perceive`); the rest shape the chat answer written from q
    (package docstring, "Answers" and "Failure model"). The named profiles (`PROFILES`)
    share the perception and answer-format constants: "chat" (the default) is this
    class's defaults, "ideal" switches the failure model off (no lapses, no
    overconfidence). Frozen: build a variant with `dataclasses.replace`.
    """

    #: Colour: von Mises concentration of the hue likelihood (orange and yellow,
    #: 22.5 deg apart in hue, are told apart at about 99 %).
    color_kappa: float = 60.0
    #: Shape: radial-profile mismatch tolerated, as a fraction of the radius.
    shape_sigma: float = 0.012
    #: Shape: the measured edge width (px at 64 px) at which the tolerance grows by sqrt 2.
    shape_edge_scale: float = 3.0
    #: Shape prototypes: rotations (deg) and edge blurs (px at 64 px) drawn at construction.
    shape_rotations: tuple[float, ...] = tuple(float(r) for r in range(-12, 13, 3))
    shape_blurs: tuple[float, ...] = (0.0, 1.0, 2.0)
    #: Pattern: the model's internal noise (grey levels per pixel) added to the measured one.
    pattern_internal_noise: float = 6.0
    #: Pattern: sd of the log contrast around its prediction, and the template error.
    pattern_contrast_sd: float = 1.5
    pattern_template_error: float = 0.25
    #: Size: sd of the measured log radius around a size word's jitter range (a sharp view;
    #: widened like the shape tolerance by the measured edge width, `shape_edge_scale`).
    size_sigma: float = 0.04
    #: Outline: sd of the rim's measured coverage excess, in units of the excess a black
    #: rim predicts (a sharp view; widened with the edge width like the shape tolerance).
    outline_sigma: float = 0.2
    #: The edge width a perfectly sharp anti-aliased edge reads (px at 64 px).
    sharp_edge_width: float = 0.55
    #: Logit penalty of a value word the model does not know, below the least likely known one.
    unknown_value_penalty: float = 4.0
    #: Answer quirks: temperature of the generated tokens' distribution (Token-Logprob,
    #: Sampling, the Top-1 confidence), and the verbal confidences' step and Top-1 floor.
    decoder_temperature: float = 0.7
    verbal_step: float = 0.05
    verbal_top1_floor: float = 0.5

    # -- failure model (package docstring, "Failure model"); all off in the "ideal" profile --
    #: Measured image quality (`vlmsearch.vlm.quality.image_quality` units, computed by the
    #: model from its own edge-width reading) at which the view counts as sharp (degradation
    #: d = 0) and as fully degraded (d = 1); d is linear in between. Rendered views read
    #: about 0.86 at blur 0, 0.45 at blur 0.5 and 0.03 at blur 1.
    quality_sharp: float = 0.85
    quality_degraded: float = 0.05
    #: Lapse probability per request and attribute: lapse_sharp + (lapse_degraded -
    #: lapse_sharp) * d ** lapse_exponent, times the attribute family's scale.
    lapse_sharp: float = 0.02
    lapse_degraded: float = 0.25
    lapse_exponent: float = 3.0
    #: Per-family multipliers of the lapse probability ((family, scale) pairs; others 1):
    #: colour, a global low-frequency cue, is misread least.
    lapse_family_scale: tuple[tuple[str, float], ...] = (("color", 0.5),)
    #: The misread value: with this probability drawn in proportion to the perception's
    #: belief in the other values (a plausible confusion: the runner-up most often),
    #: otherwise uniformly among them.
    lapse_plausible_share: float = 0.5
    #: A misreading is confident: it leaves 1 - c of its mass on the other values, with
    #: 1 - c log-uniform between these bounds (median 0.1, i.e. c = 0.9).
    lapse_doubt_range: tuple[float, float] = (0.02, 0.5)
    #: Quality-dependent overconfidence: the answer is written from softmax(g * log q) with
    #: g = 1 + overconfidence * d, so stated confidence falls more slowly than accuracy as
    #: the view degrades.
    overconfidence: float = 1.0
    #: Persistent misreadings (package docstring, "Persistent misreadings"; code in
    #: `persistent`): the share of (object fingerprint, attribute) pairs the model misreads
    #: the same way in most views of the object, times the family's lapse scale (colour
    #: half; 0 in both profiles: a fitted preset sets it through its `vlm` section), and
    #: the probability that one request about such a pair gives that confident misreading.
    persistent_rate: float = 0.0
    persistence: float = 0.85
    #: Fingerprint: the step (degrees) by which the object's measured hue offset from its
    #: colour word's reference hue is quantized (bin 0 centred on the reference hue).
    fingerprint_hue_step: float = 0.5


#: Named profiles: "chat" (default) models the failure modes of a chat VLM on top of the
#: perception; "ideal" answers from the perception alone (with the same format quirks).
PROFILES: dict[str, PerceptionConfig] = {
    "chat": PerceptionConfig(),
    "ideal": PerceptionConfig(lapse_sharp=0.0, lapse_degraded=0.0, overconfidence=0.0),
}
#: The model name each profile reports (and caches answers under).
PROFILE_MODELS: dict[str, str] = {
    "chat": "embedded-pixel-v2",
    "ideal": "embedded-pixel-v2-ideal",
}
DEFAULT_PROFILE = "chat"
