"""The task grid: ``--seeds`` ranges, ``--set KEY=V1,V2`` type-checked against each
algorithm's config dataclass, and one :class:`TaskSpec` with a stable id per combination.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import re
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from mavferry.core.errors import MavferryError
from mavferry.core.io import dumps_json
from mavferry.core.scenario import Scenario
from mavferry.sweep.algos import ALGORITHMS, AlgoRef, resolve

Value = int | float | str | bool | None
Params = tuple[tuple[str, Value], ...]


class SweepError(MavferryError):
    """A bad ``--seeds``, ``--set``, ``--algos`` or scenario list (exit 2)."""


# ---- seeds -------------------------------------------------------------------------
def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"3"``, ``"0,2,5-7"`` → sorted distinct seeds (SweepError if malformed)."""
    seeds: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", part)
        if not m:
            raise SweepError(f"--seeds {text!r}: {part!r} is not N or N-M (e.g. 0-9 or 0,2,5-7)")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise SweepError(f"--seeds {text!r}: range {part!r} runs backwards")
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


# ---- --set -------------------------------------------------------------------------
def config_fields(config_cls: type) -> dict[str, Any]:
    """Field name → resolved type annotation of a config dataclass."""
    hints = typing.get_type_hints(config_cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(config_cls)}


def type_name(tp: Any) -> str:
    """Readable name of a field type for error messages."""
    if typing.get_origin(tp) is typing.Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _convert(text: str, tp: Any) -> Value:
    """Convert one ``--set`` value to the field type ``tp`` (ValueError if it does not fit)."""
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        for choice in typing.get_args(tp):
            try:
                if _convert(text, type(choice)) == choice:
                    return typing.cast(Value, choice)
            except ValueError:
                continue
        raise ValueError("not one of the choices")
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if type(None) in args and text.lower() in ("none", "null"):
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(text, arg)
            except ValueError:
                continue
        raise ValueError("fits none of the types")
    if tp is bool:
        low = text.lower()
        if low in ("true", "yes", "1", "on"):
            return True
        if low in ("false", "no", "0", "off"):
            return False
        raise ValueError("not a boolean (true/false)")
    if tp is int:
        return int(text)
    if tp is float:
        return float(text)
    if tp is str:
        return text
    raise ValueError(f"fields of type {type_name(tp)} cannot be set from the command line")


def format_value(value: Value) -> str:
    """How a parameter value appears in settings and task ids."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


@dataclass(frozen=True)
class SetOption:
    """One ``--set KEY=V1,V2`` as typed: the key and its raw values."""

    key: str
    values: tuple[str, ...]


def parse_set_options(options: Sequence[str]) -> list[SetOption]:
    """Split ``KEY=V1,V2`` strings; SweepError for a malformed or repeated key."""
    out: list[SetOption] = []
    for opt in options:
        key, eq, rest = opt.partition("=")
        key = key.strip()
        if not eq or not key or not rest.strip():
            raise SweepError(f"--set {opt!r}: expected KEY=V1[,V2...], e.g. --set alpha=0.1,0.3")
        values = tuple(v.strip() for v in rest.split(","))
        if any(not v for v in values):
            raise SweepError(f"--set {opt!r}: empty value")
        if key == "seed":
            raise SweepError("--set seed=...: seeds are swept with --seeds (e.g. --seeds 0-9)")
        if any(o.key == key for o in out):
            raise SweepError(f"--set {key}: given twice (put every value in one --set {key}=V1,V2)")
        if len(set(values)) != len(values):
            raise SweepError(f"--set {opt!r}: a value is repeated")
        out.append(SetOption(key, values))
    return out


def algo_ref(algo: str) -> AlgoRef:
    """The registry entry of ``algo`` (SweepError for an unknown name)."""
    try:
        return ALGORITHMS[algo]
    except KeyError:
        raise SweepError(
            f"--algos: unknown algorithm {algo!r} (known: {', '.join(ALGORITHMS)})"
        ) from None


def load_config_class(algo: str) -> type:
    """Import the config dataclass of ``algo`` (SweepError if it is not available)."""
    ref = algo_ref(algo)
    try:
        cls = resolve(ref.config)
    except (ImportError, AttributeError) as exc:
        raise SweepError(f"algorithm {algo!r} is not available here: {exc}") from None
    if not dataclasses.is_dataclass(cls) or not isinstance(cls, type):
        raise SweepError(f"algorithm {algo!r}: {ref.config} is not a dataclass")
    return cls


def settings_for(algo: str, options: Sequence[SetOption]) -> list[Params]:
    """Every combination of the ``--set`` values that apply to ``algo``, type-checked.

    A key that ``algo``'s config does not have is skipped for it (it may belong to
    another algorithm of the sweep; :func:`check_keys` rejects keys nobody has).
    Each combination is validated by building the config (its ``__post_init__`` checks).
    """
    cls = load_config_class(algo)
    fields = config_fields(cls)
    axes: list[list[tuple[str, Value]]] = []
    for opt in options:
        if opt.key not in fields:
            continue
        tp = fields[opt.key]
        axis = []
        for raw in opt.values:
            try:
                axis.append((opt.key, _convert(raw, tp)))
            except ValueError:
                raise SweepError(
                    f"--set {opt.key}={raw}: {algo} needs {opt.key} to be {type_name(tp)}"
                ) from None
        axes.append(axis)
    combos: list[Params] = [tuple(c) for c in itertools.product(*axes)]
    for params in combos:
        try:
            cls(**dict(params))
        except (TypeError, ValueError) as exc:
            shown = " ".join(f"{k}={format_value(v)}" for k, v in params)
            raise SweepError(f"--set {shown}: {algo} rejects it: {exc}") from None
    return combos


def check_keys(algos: Sequence[str], options: Sequence[SetOption]) -> None:
    """SweepError for a ``--set`` key that no algorithm of the sweep has."""
    fields = {a: set(config_fields(load_config_class(a))) - {"seed"} for a in algos}
    for opt in options:
        if not any(opt.key in f for f in fields.values()):
            known = "; ".join(f"{a}: {', '.join(sorted(f))}" for a, f in fields.items())
            raise SweepError(f"--set {opt.key}: no such parameter ({known})")


# ---- tasks -------------------------------------------------------------------------
def scenario_sha(scenario: Scenario) -> str:
    """A short hash of what a scenario *is* (name, UAV, nodes, rates, home; not its path)."""
    data = {
        "name": scenario.name,
        "uav": dataclasses.asdict(scenario.uav),
        "nodes": [dataclasses.asdict(n) for n in scenario.nodes],
        "rates": scenario.rates,
        "home": [scenario.home_lat_deg, scenario.home_lon_deg],
    }
    return hashlib.sha1(dumps_json(data, sort_keys=True).encode()).hexdigest()[:12]


def setting_label(params: Params) -> str:
    """``"alpha=0.1 episodes=20"``, or ``"default"`` with no overrides."""
    return " ".join(f"{k}={format_value(v)}" for k, v in params) or "default"


_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


@dataclass(frozen=True)
class TaskSpec:
    """One training task: everything a worker needs (the scenario travels with it)."""

    scenario: Scenario
    algo: str
    seed: int
    params: Params
    config_ref: str
    train_ref: str
    sha: str
    """:func:`scenario_sha` of ``scenario``."""
    config_json: str = "{}"
    """The whole config the task trains with (defaults included), as sorted JSON: a stored
    result counts as this task's only if the code's defaults have not changed since."""

    @property
    def setting(self) -> str:
        """:func:`setting_label` of the overrides."""
        return setting_label(self.params)

    @property
    def task_id(self) -> str:
        """Stable, file-name-safe id: ``network1.td0.alpha=0.1_episodes=20.s3``."""
        slug = "_".join(f"{k}={format_value(v)}" for k, v in self.params) or "default"
        slug = _UNSAFE.sub("-", slug)
        if len(slug) > 80:
            slug = "h" + hashlib.sha1(slug.encode()).hexdigest()[:10]
        name = _UNSAFE.sub("-", self.scenario.name)
        return f"{name}.{self.algo}.{slug}.s{self.seed}"

    def key(self) -> dict[str, Any]:
        """What makes a stored result this task's (compared on resume)."""
        return {
            "scenario": self.scenario.name,
            "scenario_sha": self.sha,
            "algo": self.algo,
            "params": {k: v for k, v in self.params},
            "seed": self.seed,
            "config": json.loads(self.config_json),
        }

    def describe(self) -> dict[str, Any]:
        """JSON-safe description (results rows, failure reports)."""
        return {
            "id": self.task_id,
            **self.key(),
            "setting": self.setting,
            "scenario_source": self.scenario.source,
        }


def build_tasks(
    scenarios: Sequence[Scenario],
    algos: Sequence[str],
    seeds: Sequence[int],
    set_options: Sequence[str],
) -> list[TaskSpec]:
    """Every scenario × algorithm × setting × seed, in that nesting order."""
    if not scenarios:
        raise SweepError("no scenario given")
    if not algos:
        raise SweepError("--algos: no algorithm given")
    if len(set(algos)) != len(algos):
        raise SweepError(f"--algos {','.join(algos)}: an algorithm is repeated")
    if not seeds:
        raise SweepError("--seeds: no seed given")
    shas = {s.name: scenario_sha(s) for s in scenarios}
    for name in sorted(shas):
        group = [scenario_sha(s) for s in scenarios if s.name == name]
        if len(set(group)) < len(group):
            raise SweepError(f"scenario {name!r} is given twice")
        if len(group) > 1:
            raise SweepError(f"scenario name {name!r} is used by two different scenarios")
    for a in algos:
        algo_ref(a)
    options = parse_set_options(set_options)
    check_keys(algos, options)
    per_algo = {a: settings_for(a, options) for a in algos}
    tasks = []
    for sc in scenarios:
        for a in algos:
            ref = ALGORITHMS[a]
            cls = load_config_class(a)
            for params in per_algo[a]:
                for seed in seeds:
                    cfg = dataclasses.asdict(cls(**dict(params), seed=int(seed)))
                    conf = dumps_json(cfg, sort_keys=True, default=str)
                    tasks.append(
                        TaskSpec(
                            sc, a, int(seed), params, ref.config, ref.train, shas[sc.name], conf
                        )
                    )
    return tasks
