"""Run a small study and a set of embedded-VLM answers; print what the seeds determine.

Run as a script in a subprocess (`python tests/repro/probe.py OUT`) under a chosen
OpenBLAS kernel (OPENBLAS_CORETYPE) or numpy SIMD level (NPY_DISABLE_CPU_FEATURES):
`test_cross_kernel.py` compares the bytes across such runs. Writes OUT/trials-*.csv and
OUT/answers.txt and prints one JSON line saying which kernel and SIMD level really ran.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from vlmsearch.config import get_preset
from vlmsearch.study.conditions import PAPER_CONDITIONS, parse_conditions
from vlmsearch.study.search_study import run_search_study
from vlmsearch.study.targets import make_target_set
from vlmsearch.vlm import INTERFACES, AttributeQuery, EmbeddedVLM, get_interface
from vlmsearch.world import PAPER_VOCABULARY

#: (preset, trials): the fitted paper regime and the first version's wide view.
STUDIES = (("paper", 2), ("wide-view", 2))
#: the paper's seven, and the field baselines whose goals are argmaxes too
CONDITIONS = (*PAPER_CONDITIONS, *parse_conditions("frontier,greedy"))
PAPER_ATTRS = [AttributeQuery(f.name, f.values) for f in PAPER_VOCABULARY]


def _runtime() -> dict[str, object]:
    import numpy as np

    info: dict[str, object] = {"numpy": np.__version__}
    try:
        from threadpoolctl import threadpool_info

        info["blas"] = [(d.get("internal_api"), d.get("architecture")) for d in threadpool_info()]
    except ImportError:  # the dev extra brings threadpoolctl (through scikit-learn)
        info["blas"] = None
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as feats
    except ImportError:  # numpy 1.x
        from numpy.core._multiarray_umath import __cpu_features__ as feats  # type: ignore
    info["simd"] = sorted(k for k, v in feats.items() if v)
    return info


def answers() -> str:
    """Every interface's raw answer text for 24 blurred targets (the embedded VLM)."""
    vlm = EmbeddedVLM()
    lines = []
    for i, r in enumerate(make_target_set(24, seed=5)):
        for name in sorted(INTERFACES):
            for req in get_interface(name).build_requests(r.image, PAPER_ATTRS, i):
                for c in vlm.complete(req).choices:
                    lines.append(f"{i}\t{name}\t{c.text}\t{c.logprobs!r}")
    return "\n".join(lines) + "\n"


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    digests = {}
    for preset, trials in STUDIES:
        folder = out / preset
        run_search_study(
            get_preset(preset),
            CONDITIONS,
            folder,
            trials=trials,
            executor="serial",
            progress=False,
            plot=False,
        )
        data = (folder / "trials.csv").read_bytes()
        (out / f"trials-{preset}.csv").write_bytes(data)
        digests[preset] = hashlib.sha256(data).hexdigest()
    text = answers()
    (out / "answers.txt").write_text(text)
    digests["answers"] = hashlib.sha256(text.encode()).hexdigest()
    print(json.dumps({"runtime": _runtime(), "digests": digests}))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
