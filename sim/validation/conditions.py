"""The conditions a validation varies: ``--vary`` specs over the fields of :class:`Perturbation` (except
``rng``) and of :class:`Sensing` (its numeric fields except ``seed``).

    KEY=LO:HI        uniform on [LO, HI]
    KEY=N(MU,SIGMA)  normal, truncated at MU +- 3 SIGMA (redrawn outside)
    KEY=VALUE        fixed

The keys are found by introspecting the dataclasses, so a field added to either is variable at once. Each
bad spec is a :class:`ConditionError` with one line naming the flag, the key and the problem; a value the
field forbids is reported in the dataclass's own words (both ends of a range, and MU +- 3 SIGMA, are
checked). Trial i's conditions are drawn from ``SeedSequence([seed, i])`` only, so trial i is the same
whatever the number of trials.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.execution.execute import Perturbation
from sim.execution.sensing import Sensing

__all__ = [
    "ConditionError",
    "VarySpec",
    "build_conditions",
    "known_keys",
    "parse_vary",
    "trial_conditions",
    "trial_noise_seed",
]

FLAG = "--vary"
TRUNCATE_SIGMAS = 3.0
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_NORMAL = re.compile(rf"^N\(\s*({_NUMBER})\s*,\s*({_NUMBER})\s*\)$", re.IGNORECASE)


class ConditionError(ValueError):
    """A bad ``--vary`` spec or ``vary=`` entry; the message is one line naming the flag and the key."""


def _numeric_fields(cls: Any, skip: set[str]) -> dict[str, type]:
    """{field: int or float} for the fields of ``cls`` whose default is a number (not a bool)."""
    out: dict[str, type] = {}
    for f in dataclasses.fields(cls):
        if f.name in skip or f.default is dataclasses.MISSING:
            continue
        d = f.default
        if isinstance(d, bool) or not isinstance(d, int | float):
            continue
        out[f.name] = int if isinstance(d, int) else float
    return out


def known_keys() -> dict[str, tuple[str, type]]:
    """{key: (target, int or float)}: every variable key, target "perturbation" or "sensing"."""
    keys = {k: ("perturbation", t) for k, t in _numeric_fields(Perturbation, {"rng"}).items()}
    keys |= {k: ("sensing", t) for k, t in _numeric_fields(Sensing, {"seed"}).items() if k not in keys}
    return keys


@dataclass(frozen=True)
class VarySpec:
    """One varied key: ``kind`` "uniform" (a = LO, b = HI), "normal" (a = MU, b = SIGMA) or "fixed" (a)."""

    key: str
    kind: str
    a: float
    b: float = 0.0
    target: str = "perturbation"
    integer: bool = False

    @property
    def bounds(self) -> tuple[float, float]:
        """The box the falsifier searches: [LO, HI], MU +- 3 SIGMA, or the fixed value."""
        if self.kind == "uniform":
            return self.a, self.b
        if self.kind == "normal":
            return self.a - TRUNCATE_SIGMAS * self.b, self.a + TRUNCATE_SIGMAS * self.b
        return self.a, self.a

    def sample(self, rng: np.random.Generator) -> float:
        if self.kind == "uniform":
            x = float(rng.uniform(self.a, self.b))
        elif self.kind == "normal":
            x = self.a
            if self.b > 0:
                while True:  # truncated at +- 3 sigma (redraw: 0.27 % of draws)
                    z = float(rng.standard_normal())
                    if abs(z) <= TRUNCATE_SIGMAS:
                        break
                x = self.a + self.b * z
        else:
            x = self.a
        return self.cast(x)

    def cast(self, x: float) -> float:
        return int(round(x)) if self.integer else float(x)

    def describe(self) -> str:
        if self.kind == "uniform":
            return f"{self.key}={self.a:g}:{self.b:g}"
        if self.kind == "normal":
            return f"{self.key}=N({self.a:g},{self.b:g})"
        return f"{self.key}={self.a:g}"


def _number(text: str, key: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ConditionError(f"{FLAG} {key}: {what}: expected a number, got {text.strip()!r}") from None
    if not math.isfinite(x):
        raise ConditionError(f"{FLAG} {key}: {what}: expected a finite number, got {text.strip()!r}")
    return x


def _check_value(key: str, target: str, value: float, where: str) -> None:
    """Let the dataclass's own validation speak for a value of ``key``."""
    cls = Perturbation if target == "perturbation" else Sensing
    try:
        cls(**{key: value})
    except (ValueError, TypeError) as exc:
        raise ConditionError(f"{FLAG} {key}: {where}: {str(exc).splitlines()[0]}") from None


def _spec(key: str, value: Any) -> VarySpec:
    known = known_keys()
    if key not in known:
        raise ConditionError(f"{FLAG} {key}: unknown key (known: {', '.join(sorted(known))})")
    target, typ = known[key]
    integer = typ is int
    if isinstance(value, bool):
        raise ConditionError(f"{FLAG} {key}: expected LO:HI, N(MU,SIGMA) or a number, got {value!r}")
    if isinstance(value, int | float):
        spec = VarySpec(key, "fixed", _number(str(value), key, "value"), target=target, integer=integer)
    elif isinstance(value, tuple | list) and len(value) == 2:
        lo, hi = (_number(str(v), key, w) for v, w in zip(value, ("LO", "HI"), strict=True))
        spec = _range(key, lo, hi, target, integer)
    elif isinstance(value, str):
        text = value.strip()
        m = _NORMAL.match(text)
        if m:
            mu, sigma = _number(m[1], key, "MU"), _number(m[2], key, "SIGMA")
            if sigma < 0:
                raise ConditionError(f"{FLAG} {key}: N({m[1]},{m[2]}): SIGMA must be >= 0, got {sigma:g}")
            spec = VarySpec(key, "normal", mu, sigma, target=target, integer=integer)
        elif text.upper().startswith("N("):
            raise ConditionError(f"{FLAG} {key}: expected N(MU,SIGMA) with two numbers, got {text!r}")
        elif ":" in text:
            lo_t, _, hi_t = text.partition(":")
            spec = _range(key, _number(lo_t, key, "LO"), _number(hi_t, key, "HI"), target, integer)
        else:
            spec = VarySpec(key, "fixed", _number(text, key, "value"), target=target, integer=integer)
    else:
        raise ConditionError(f"{FLAG} {key}: expected LO:HI, N(MU,SIGMA) or a number, got {value!r}")
    lo, hi = spec.bounds
    if spec.kind == "fixed":
        _check_value(key, target, spec.cast(lo), spec.describe())
    else:
        where = spec.describe() + (" at -3 sigma" if spec.kind == "normal" else " (LO)")
        _check_value(key, target, spec.cast(lo), where)
        where = spec.describe() + (" at +3 sigma" if spec.kind == "normal" else " (HI)")
        _check_value(key, target, spec.cast(hi), where)
    return spec


def _range(key: str, lo: float, hi: float, target: str, integer: bool) -> VarySpec:
    if lo > hi:
        raise ConditionError(f"{FLAG} {key}: LO:HI with LO > HI ({lo:g} > {hi:g})")
    return VarySpec(key, "uniform", lo, hi, target=target, integer=integer)


def parse_vary(items: list[str] | Mapping[str, Any] | None) -> tuple[VarySpec, ...]:
    """The specs of ``--vary`` items (``["KEY=LO:HI", ...]``) or of a mapping ``{key: "LO:HI" | "N(MU,SIGMA)"
    | number | (LO, HI)}``, sorted by key. Raises :class:`ConditionError` (one line)."""
    pairs: list[tuple[str, Any]] = []
    if isinstance(items, Mapping):
        pairs = [(str(k), v) for k, v in items.items()]
    else:
        for item in items or []:
            key, sep, value = str(item).partition("=")
            if not sep or not key.strip() or not value.strip():
                raise ConditionError(f"{FLAG}: expected KEY=LO:HI, KEY=N(MU,SIGMA) or KEY=VALUE, got {item!r}")
            pairs.append((key.strip(), value))
    seen: set[str] = set()
    specs = []
    for key, value in pairs:
        if key in seen:
            raise ConditionError(f"{FLAG} {key}: given twice")
        seen.add(key)
        specs.append(_spec(key, value))
    return tuple(sorted(specs, key=lambda s: s.key))


def trial_conditions(specs: tuple[VarySpec, ...], seed: int, trial: int) -> dict[str, float]:
    """The varied values of trial ``trial``: drawn from ``SeedSequence([seed, trial])`` in key order."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(trial)]))
    return {s.key: s.sample(rng) for s in specs}


def trial_noise_seed(seed: int, trial: int) -> int:
    """The seed of trial ``trial``'s noise (actuator noise, sensing): its own stream beside the conditions'."""
    ss = np.random.SeedSequence([int(seed), int(trial), 1])
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def build_conditions(values: Mapping[str, float], noise_seed: int, mode: str = "ekf") -> tuple[Perturbation, Sensing]:
    """The Perturbation and the Sensing (``mode`` "ekf" or "ideal") of one trial's ``values``; both noise
    streams are seeded with ``noise_seed``."""
    known = known_keys()
    pert = {k: v for k, v in values.items() if known[k][0] == "perturbation"}
    sens = {k: v for k, v in values.items() if known[k][0] == "sensing"}
    perturbation = Perturbation(**{k: float(v) for k, v in pert.items()}, rng=np.random.default_rng(noise_seed))
    return perturbation, Sensing(**sens, seed=noise_seed, mode=mode)
