"""The embedded offline VLM: a pixel-reading perception model behind a chat-style interface.

`EmbeddedVLM` implements the `Backend` protocol. It never sees the scenario or the
attribute truth: it reads only the image and the words of the request (prompt,
system prompt, JSON schema, sampling parameters), exactly what an
OpenAI-compatible server receives, so `vlmsearch vlm serve` wraps it unchanged.

Perception (`perceive`): every number comes from the pixels.

* Segmentation (`vlm.pixels.segment_object`, shared with the agent's image-quality
  metric): the coloured object against the grey background gives a coverage map alpha
  free of the pattern, the object's hue direction, and its measured edge blur (the same
  32-ray scan as `vlm.quality.edge_width`).
* Colour: the hue direction of the summed chroma vector against the hue of each
  colour word's reference sRGB (`COLOR_RGB`, prior knowledge of colour words);
  log-likelihood kappa * R * cos(angle), R the chroma vectors' agreement (1 for
  one clean hue). Hue survives blur (mixing with grey does not change it), so
  colour degrades last.
* Shape: the silhouette's radial profile r(theta) (48 rays from the coverage
  centroid, r = integral of alpha along the ray, scale-normalized) against
  prototypes the model draws itself from `render.SHAPES` at construction (rotations
  -12..12 deg, edge blur 0-2 px at 64 px). Log-likelihood -d^2 / (2 s^2) with d the
  RMS distance to the best prototype and s = shape_sigma * sqrt(1 + (w / 3 px)^2):
  the measured edge width w widens it because a soft boundary is located less
  precisely. Blur beyond the prototypes rounds corners, so hexagons and stars
  drift to "circle" at the strongest blur.
* Pattern: the object's interior luminance, corrected for coverage, windowed,
  Fourier transformed; energy in three bands around the pattern frequency (one
  period per 1/8 of the view): along y (stripes), along x (dots add it to y), and
  diagonal at sqrt(2) x the frequency (checkerboard; dots add a little). The
  noise floor per frequency bin is measured (median of the high frequencies)
  plus an internal noise of `pattern_internal_noise` grey levels per pixel, the
  model's limited contrast sensitivity. Each pattern predicts its band energies
  at the measured edge blur from its own textures (drawn from `render.PATTERNS`
  at construction) and the object's measured brightness; the likelihood
  marginalizes the unknown contrast (log-normal prior, sd `pattern_contrast_sd`)
  under a Gaussian band model with 25 % template error; "solid" predicts no
  excess. At strong blur the predictions of every pattern fall below the noise,
  so all patterns become nearly equally likely: texture degrades first.
* Size and outline (`render.SIZES`, `render.OUTLINES`; docs/families/perception.md):
  the object's area (its total chroma over the chroma of its fully covered interior,
  which blur conserves) against each shape's own area at each size's radius, mixed over
  the shape reading; the rim's signed area (coverage without chroma: a black rim adds
  coverage, a white one takes it away) against each outline's. Strong rim pixels are
  cleared before the colour, shape and pattern readers run; a rimless view passes them
  the very same array.
* Any other family ("material", "lid colour") the model cannot perceive:
  `check_attributes` refuses it before a request is sent (`model.check_perceivable`).

Answers (`complete`): a small request reader (`reading.recognise`) recovers the
attributes, their values and the answer format from the prompt wording, through the answer
writers registered per interface name (`writers.ANSWER_WRITERS`, `register_answer_writer`:
each declares its interface's format marker and reads its prompt back), falling back on the
JSON schema's structure; a request it cannot read gets a polite refusal text, and a request
naming an interface that has no writer raises `NoAnswerWriterError`. The interfaces
themselves (`vlmsearch.vlm.interfaces`) know nothing of this model. Each attribute's answer
is written from a *reading* r (`EmbeddedVLM.reading`): the perception q, passed through the
failure model below (in the "ideal" profile r = q). The writer that recognised the request
writes the answer (`AnswerWriter.write`, with the generic helpers of
`answers.AnswerContext`; the paper's six in `formats`) in the format asked, as a chat VLM
would, with these modelled quirks (documented so a study can tell them from perception):

* answer distribution: generated tokens (Token-Logprob, Sampling, the Top-1
  confidence) follow r_dec = softmax(log r / 0.7), sharper than r, as
  chat-tuned models' token probabilities are overconfident;
* Direct-Score: integer scores round(10 * r_v / max r), a 0-10 scale relative to
  the best value (values below 5 % of the best score 0);
* Direct-Probability: r rounded to 2 decimals (the sum may be 0.99 or 1.01);
* Token-Logprob: the letter of argmax r_dec (temperature 0) or a sample from
  r_dec^(1/T), with `top_logprobs` alternatives ranked by log-probability: the
  K labels and non-label tokens ("The", "Option", ...) at 1e-7 each, so a label
  less likely than that drops out of a short top list;
* Sampling: each of n choices draws each attribute from r_dec^(1/T)
  independently (T = 0 gives the argmax every time);
* Verbalized-Top-1: argmax r with confidence max r_dec rounded to 5 % steps and
  never below 50 %, the coarse, overconfident verbal confidence reported by Xiong
  et al. (ICLR 2024);
* Verbalized-Top-k: the k most likely values of r with probabilities rounded to
  5 % steps, at least 5 % each, the first lowered so the listed sum stays <= 1
  (better calibrated than Top-1, as Tian et al., EMNLP 2023, found).

Failure model (profile "chat", the default; constants in `PerceptionConfig`;
code in `failure`).
The perception alone is too good to be a stand-in for a chat VLM: on the
paper's 3x3x3 vocabulary it reads colour and shape correctly at every blur and
is never confidently wrong, so reliability weights would have nothing to
correct. Chat VLMs instead make occasional *confident* mistakes, more often on
degraded inputs: they hallucinate objects and attributes (Li et al., "POPE",
EMNLP 2023; Guan et al., "HallusionBench", CVPR 2024; Liu et al., "A survey on
hallucination in large vision-language models", arXiv 2024), lose accuracy
under blur and other image corruptions (Qiu et al., "Benchmarking robustness of
multimodal image-text models under distribution shift", DMLR 2024), and their
stated confidence is mostly too high (Xiong et al., ICLR 2024; Groot &
Valdenegro-Toro, "Overconfidence is key", TrustNLP 2024). On
this task GPT-4o-mini's pooled accuracy is 0.89-0.93 with Direct-Score NLL
0.56 and a false-confidence rate of 2 % (paper Sec. V-A). The model adds two
failure modes on top of the unchanged perception, both driven only by what the
model measures from the pixels - the image quality it computes from its own
edge-width reading, on `image_quality`'s scale (about 0.86 sharp, 0.03 at the
strongest blur) - never by the truth:

* degradation d = clip((0.85 - quality) / (0.85 - 0.05), 0, 1);
* overconfidence: r = softmax(g log q) with g = 1 + 1.0 d, so the stated
  confidence falls more slowly than accuracy as the view degrades (g = 2 at the
  blurriest: the perception there is underconfident, so this is mild);
* lapses (hallucinated readings): per request and attribute, with probability
  (0.02 + 0.23 d^3) x family scale (colour 0.5, a global low-frequency cue that
  blur leaves intact; others 1), i.e. 2 % on sharp views, about 5 % at blur
  0.5 and 25 % (colour 12.5 %) at the blurriest, the answer comes from a
  confident misreading instead: another value v than r's argmax - drawn half
  the time in proportion to r over the other values (a plausible confusion, the
  runner-up most often), otherwise uniformly - gets c = 1 - doubt with doubt
  log-uniform in [0.02, 0.5] (median c = 0.9); the doubt is shared by the other
  values in proportion to r (`misread`). Every interface then writes its answer
  from that reading with its own quirks: the formats, not per-interface
  constants, make their calibration differ (a misreading at c = 0.97 is a hard
  0 for the truth in Direct-Score, 0.03 in Direct-Probability, 20 wrong samples
  of 20 in Sampling).

A lapse is a property of one request's reading of the image: it is drawn from a
generator keyed by the image, system prompt, answer format, attribute (name and
value set, not their order) and the request seed (`failure.lapse_rng`) - not the
prompt's wording, JSON schema or decoding parameters. So the same request is
always misread the same way, while another view or another seed draws anew:
repeated looks help, with diminishing returns where the perception itself is
unsure. For Sampling the lapse is shared by the n samples of one request (a
systematic misreading: the samples share the model's view of the image and
differ only in decoding), so consistency does not reveal it; a backend without
`n` support gets n requests with their own seeds and so independent lapses.
The failure model changes no perception: `perceive` still returns q.

Persistent misreadings (constants `persistent_rate`, `persistence`,
`fingerprint_hue_step`; code in `persistent`). Lapses are redrawn per request, so a
second look fixes them and a planner that looks twice never commits to a distractor.
A chat VLM's errors are also tied to the image: some inputs it misreads however it is
asked (Tong et al., "Eyes wide shut? Exploring the visual shortcomings of multimodal
LLMs", CVPR 2024: systematic failures on specific images), and an error made
consistently is one that consistency-based confidence (Xiong et al., ICLR 2024) cannot
expose. The model keeps such misreadings per *object*, recognised from the pixels
alone:

* fingerprint: the colour and shape words it reads (the top log-likelihoods over every
  word it knows) and the object's measured hue (the summed chroma's direction) minus
  that colour's reference hue, quantized in steps of `fingerprint_hue_step` = 0.5 deg.
  Rendered objects of one kind differ slightly in hue when the world has
  `appearance_jitter` > 0 (`world.render.draw_style`: up to +/- 5.6 deg at jitter 1);
  texture, the cue blur wipes out first, is left out;
* per (fingerprint, attribute name and value set), a SHA-256 digest decides once whether
  the pair is persistently misread (with probability `persistent_rate` times the
  family's lapse scale: colour half) and as which value (k = 1..K-1 places after the
  perceived value in sorted order);
* in each request about such a pair, with probability `persistence` (drawn from the
  request's lapse generator, after the lapse draws), the reading is the confident
  misreading of that value (`failure.confident_reading`, the shape of a lapse); otherwise
  the lapse model applies as usual.

`persistent_rate` is 0 in both profiles, so their answers are unchanged; a fitted preset
sets it through its `vlm` section. Evidence for the fingerprint (paper vocabulary, 270
objects x 20 views, each view its own pose, pattern phase and noise): the share of
views giving the object's modal fingerprint is 0.997 / 0.994 / 0.994 at blur 0 / 0.5 / 1
and 0.996 at blur ~ U[0, 1] with `appearance_jitter` 0.5, and 0.999 / 0.994 / 0.992, U:
0.995 at jitter 1.0; two different objects of the same kind share a fingerprint in
10.5 % of pairs at jitter 0.5 and 5.2 % at jitter 1.0 (30 objects per kind, blur
U[0, 1]), and always at jitter 0 (then a misreading is a property of the kind). With
`appearance_jitter` 1, persistent_rate 0.10, persistence 0.85 and weaker independent
lapses (lapse_sharp 0.005, lapse_degraded 0.03) the interface study (500 targets, blur
U[0, 1], all six interfaces) gives pooled accuracy 0.900 (0.894-0.911 over target seeds
0-4), inside the paper's 0.89-0.93; about 8 % of object-attribute pairs of the paper
vocabulary are then persistently misread, the share an exploration found to make the
search study's planners commit to a distractor (DESIGN.md section 4).

Profiles (`PROFILES`, `EmbeddedVLM(profile=...)`, `make_backend("embedded")` /
`make_backend("embedded-ideal")`): "chat" reports model "embedded-pixel-v2",
"ideal" (no overconfidence, no lapses: the behaviour before the failure model)
"embedded-pixel-v2-ideal", so their cached answers never mix. Constants set on top of
a profile (`EmbeddedVLM(overrides=...)`, a preset's `vlm` section through
`make_backend(..., vlm=...)`) that differ from the profile's add a digest of the
differences to the name (e.g. "embedded-pixel-v2+41805438", `model.model_name`).

Determinism: the same request (image bytes, prompt, system prompt, schema,
sampling parameters including the seed) gives the same answer, because sampling
and lapses draw from generators seeded by SHA-256 digests of the request.
Interfaces other than Token-Logprob and Sampling answer identically in every one
of n choices. Usage counts are estimates (4 characters per token, 85 tokens per
image).

Modules, one concern each: `config` (`PerceptionConfig`, `PROFILES`), `perception`
(pixels -> `Percept` -> q), `failure` (overconfidence, lapses, misreadings),
`persistent` (fingerprint, persistently misread pairs),
`writers` (`AnswerWriter`, the registry of writers by interface name), `formats` (the
paper's six writers), `reading` (which interface asks what), `answers` (`AnswerContext`:
rounding, JSON and letter-token choices, refusal, usage), `model` (`EmbeddedVLM`).
"""

from __future__ import annotations

from vlmsearch.vlm.embedded.answers import (
    FILLER_LOGPROB,
    FILLER_TOKENS,
    IMAGE_TOKENS,
    REFUSAL_TEXT,
    AnswerContext,
)
from vlmsearch.vlm.embedded.config import DEFAULT_PROFILE, PROFILE_MODELS, PROFILES
from vlmsearch.vlm.embedded.failure import (
    confident_reading,
    degradation,
    lapse_probability,
    misread,
)
from vlmsearch.vlm.embedded.model import EMBEDDED_CAPABILITIES, OVERRIDABLE
from vlmsearch.vlm.embedded.perception import KNOWN_VALUES, distribution_from_percept
from vlmsearch.vlm.embedded.persistent import fingerprint, persistent_rate_of, persistent_shift
from vlmsearch.vlm.embedded.writers import (
    ANSWER_WRITERS,
    AnswerWriter,
    JSONAnswerWriter,
    NoAnswerWriterError,
    Question,
    answer_writer,
    register_answer_writer,
)

__all__ = [
    "ANSWER_WRITERS",
    "DEFAULT_PROFILE",
    "EMBEDDED_CAPABILITIES",
    "FILLER_LOGPROB",
    "FILLER_TOKENS",
    "IMAGE_TOKENS",
    "KNOWN_VALUES",
    "OVERRIDABLE",
    "PROFILES",
    "PROFILE_MODELS",
    "REFUSAL_TEXT",
    "AnswerContext",
    "AnswerWriter",
    "JSONAnswerWriter",
    "NoAnswerWriterError",
    "Question",
    "answer_writer",
    "confident_reading",
    "degradation",
    "distribution_from_percept",
    "fingerprint",
    "lapse_probability",
    "misread",
    "persistent_rate_of",
    "persistent_shift",
    "register_answer_writer",
]
