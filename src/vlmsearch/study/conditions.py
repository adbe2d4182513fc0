"""Search-study conditions: any registered planner plus its parameters, from a spec.

A condition is named by a spec ``name`` or ``name:key=value:key=value`` over the planner
registry (`vlmsearch.planning.PLANNERS`, plugins included): ``random``, ``coverage``,
``eig:alpha=0.5:beta=0.5``. Keys are checked against the planner's constructor and values
converted by its annotations; bare values fill the planner's ``spec_positional`` names, so
the older ``eig:0.5:0.5`` still parses. The file key and display label come from the
planner class (``condition_key``/``condition_label`` class methods) or from a generic rule,
never from parsing a string back. The paper's seven conditions are `PAPER_CONDITIONS`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from vlmsearch.errors import ConfigError
from vlmsearch.planning import PLANNERS, get_params, make_planner
from vlmsearch.planning.base import check_run_params
from vlmsearch.registry import format_spec, parse_spec

__all__ = ["PAPER_CONDITIONS", "Condition", "parse_condition", "parse_conditions"]


@dataclass(frozen=True)
class Condition:
    """One arm of the search study."""

    key: str  # stable id used in files, e.g. "eig-0.5-0.5"
    label: str  # display name, e.g. "Balanced (.5,.5)"
    planner: str
    params: tuple[tuple[str, Any], ...] = field(default=())

    def params_dict(self) -> dict[str, Any]:
        """The parameters the spec set (the planner's defaults fill the rest)."""
        return dict(self.params)

    @property
    def spec(self) -> str:
        """The canonical spec of this condition (parses back to an equal condition)."""
        return format_spec(self.planner, self.params_dict())

    def planner_params(self) -> dict[str, Any]:
        """Every parameter of the planner this condition builds (`get_params`), defaults too."""
        return get_params(make_planner(self.planner, **self.params_dict()))


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return f"{v:g}" if isinstance(v, float) else str(v)


def generic_key(name: str, params: dict[str, Any]) -> str:
    """``name`` or ``name-k=v-k=v``: unique per (planner, set parameters)."""
    return "-".join([name, *(f"{k}={_fmt(v)}" for k, v in params.items())])


def generic_label(name: str, params: dict[str, Any], display: str | None = None) -> str:
    base = display or name.replace("-", " ").replace("_", " ").title()
    if not params:
        return base
    return f"{base} ({', '.join(f'{k}={_fmt(v)}' for k, v in params.items())})"


def parse_condition(spec: str) -> Condition:
    """Parse a condition spec into a `Condition`; any mistake raises one-line `ConfigError`."""
    text = str(spec).strip()
    name = text.split(":", 1)[0].strip().lower()
    if name not in PLANNERS:
        known = ", ".join(PLANNERS.names())
        raise ConfigError(
            f"unknown condition {spec!r}; planners: {known} (spec: name or name:key=value)"
        )
    cls = PLANNERS[name]
    parsed = parse_spec(text, positional=tuple(getattr(cls, "spec_positional", ())))
    check_run_params(parsed.params, f"condition {text!r}")  # the horizon: search.horizon
    try:
        checked = PLANNERS.check_params(name, parsed.params)
        order = list(PLANNERS.parameters(name))
        params = {k: checked[k] for k in order if k in checked}
        planner = make_planner(name, **params)
    except ConfigError as exc:
        raise ConfigError(f"bad condition {spec!r}: {exc}") from None
    full = get_params(planner)
    key_fn = getattr(cls, "condition_key", None)
    label_fn = getattr(cls, "condition_label", None)
    key = key_fn(params, full) if callable(key_fn) else generic_key(name, params)
    label = (
        label_fn(params, full)
        if callable(label_fn)
        else generic_label(name, params, getattr(cls, "display_name", None))
    )
    return Condition(str(key), str(label), name, tuple(params.items()))


def parse_conditions(specs: str) -> tuple[Condition, ...]:
    """Comma-separated specs, or `paper` for the paper's seven."""
    if specs.strip().lower() in ("paper", "all"):
        return PAPER_CONDITIONS
    out = tuple(parse_condition(s) for s in specs.split(",") if s.strip())
    if not out:
        raise ConfigError("no condition given")
    keys = [c.key for c in out]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"repeated condition in {specs!r}")
    return out


PAPER_CONDITIONS: tuple[Condition, ...] = tuple(
    parse_condition(s)
    for s in (
        "random",
        "coverage",
        "eig:alpha=1:beta=0",
        "eig:alpha=0.75:beta=0.25",
        "eig:alpha=0.5:beta=0.5",
        "eig:alpha=0.25:beta=0.75",
        "eig:alpha=0:beta=1",
    )
)
