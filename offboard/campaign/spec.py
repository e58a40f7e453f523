"""Campaign files: schema, validation with field-named errors, sampling, and the list of runs.

A campaign (YAML, see missions/campaigns/*.yaml and docs/campaigns.md) names missions and controllers,
a seed, and distributions or grids over the uncertainty set (:data:`PARAMETERS`). It expands into
*samples* (one point of the uncertainty set each: every grid point times ``samples`` random draws, plus
the nominal point) and *runs* (a sample flown by one controller on one mission).

Determinism: the values of sample ``s`` and the seed of its simulation (sensor noise, gusts) come from
``numpy.random.SeedSequence([campaign seed, s])`` only, never from the worker or the order in which runs
finish; all controllers and missions fly the same samples (common random numbers).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..mission import CONTROLLERS, MISSION_DIR, MissionError, read_yaml_text, resolve_mission_path

CAMPAIGN_DIR = MISSION_DIR / "campaigns"
MODES = ("simulate", "loopback")
CAMPAIGN_CONTROLLERS = tuple(c for c in CONTROLLERS if c != "l1-onboard")
NOMINAL_SAMPLE = -1


class CampaignError(ValueError):
    """A campaign file is wrong. ``field`` is the dotted path of the offending entry."""

    def __init__(self, field: str, message: str, source: str | None = None):
        self.field = field
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: {message}")


@dataclass(frozen=True)
class ParamDef:
    """One dimension of the uncertainty set.

    nominal: its value at the nominal point (None: the mission's own, e.g. the control rate);
    lo, hi: the accepted range; models: the plant models it applies to ("generic": the paper's plant,
    "px4_sih": the SIH twin); modes: simulate and/or loopback.
    """

    name: str
    unit: str
    nominal: float | None
    lo: float
    hi: float
    doc: str
    models: tuple[str, ...] = ("generic", "px4_sih")
    modes: tuple[str, ...] = MODES
    integer: bool = False


PARAMETERS: dict[str, ParamDef] = {p.name: p for p in (
    ParamDef("mass_ratio", "", 1.0, 0.2, 3.0, "true mass / the scenario's mass"),
    ParamDef("kappa_v_ratio", "", 1.0, 0.2, 3.0,
             "true thrust gain kappa_v / the believed one (thrust-model error)"),
    ParamDef("kappa_omega_ratio", "", 1.0, 0.2, 5.0,
             "true torque gain kappa_omega / the scenario's (generic: E scaled; SIH: inertia / ratio)"),
    ParamDef("kappa_omega_coupling", "", 0.0, -0.5, 0.5,
             "off-diagonal torque coupling added to E, as a fraction of E's mean diagonal", models=("generic",)),
    ParamDef("drag_ratio", "", 1.0, 0.0, 10.0, "true drag / the scenario's"),
    ParamDef("wind_mps", "m/s", 0.0, 0.0, 30.0, "mean horizontal wind speed"),
    ParamDef("wind_direction_deg", "deg", 0.0, -360.0, 720.0, "direction the wind blows towards (0 = north)"),
    ParamDef("gust_sigma_mps", "m/s", 0.0, 0.0, 10.0, "1-sigma of the Gauss-Markov gusts per axis"),
    ParamDef("payload_kg", "kg", 0.0, -1.0, 3.0, "mass step (payload picked up > 0, dropped < 0)"),
    ParamDef("payload_t_s", "s", None, 0.0, 3600.0, "mission time of the mass step (default: half-way)"),
    ParamDef("rate_gain_ratio", "", 1.0, 0.1, 5.0,
             "autopilot rate-loop gain / nominal (SIH: MC_*RATE_K; generic: rate PID P, I, D)"),
    ParamDef("rate_tau_s", "s", None, 0.001, 1.0,
             "first-order rate-loop time constant (generic plant; replaces its PID)", models=("generic",)),
    ParamDef("rate_dead_time_s", "s", 0.0, 0.0, 0.5,
             "rate-loop dead time, added to the command delay (whole control periods)"),
    ParamDef("rate_hz", "Hz", None, 10.0, 2000.0, "control rate (default: the mission's)"),
    ParamDef("latency_s", "s", 0.0, 0.0, 0.5,
             "one-way latency (simulate: whole control periods of command delay; loopback: both directions)"),
    ParamDef("loss", "", 0.0, 0.0, 0.9, "packet loss probability per direction", modes=("loopback",)),
    ParamDef("A_t", "1/s", None, -2000.0, -0.01, "the law's attitude gain A_t (default: the mission's)"),
)}

DIST_KINDS = ("uniform", "loguniform", "normal", "choice", "grid", "linspace")


@dataclass(frozen=True)
class Dist:
    """A parameter's distribution. kind: fixed | uniform | loguniform | normal | choice | grid."""

    kind: str
    args: tuple[float, ...]

    @property
    def is_grid(self) -> bool:
        return self.kind == "grid"

    def sample(self, rng: np.random.Generator, p: ParamDef) -> float:
        a = self.args
        if self.kind == "fixed":
            x = a[0]
        elif self.kind == "uniform":
            x = float(rng.uniform(a[0], a[1]))
        elif self.kind == "loguniform":
            x = float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        elif self.kind == "normal":
            x = float(min(max(rng.normal(a[0], a[1]), p.lo), p.hi))
        elif self.kind == "choice":
            x = float(a[int(rng.integers(len(a)))])
        else:  # pragma: no cover - grids are expanded, not sampled
            raise ValueError(self.kind)
        return float(round(x)) if p.integer else x


@dataclass(frozen=True)
class FailureRules:
    """Thresholds of the outcome classification (docs/campaigns.md).

    saturation_share: a run saturates when its thrust or body-rate command sits at a bound for more than
    this share of the mission; hf_rate_rad_s: sampled-data instability when the commanded roll/pitch
    rates oscillate at the sampling rate with more than this amplitude, measured on the worse axis as
    rms(second difference of the commanded rate) / 4 (a +-a oscillation at the Nyquist rate gives a), or
    when the body-rate command sits at its clamp for more than limit_cycle_share of the mission (the
    saturated limit cycle an unstable sampled-data loop settles into).
    """

    saturation_share: float = 0.05
    hf_rate_rad_s: float = 0.3
    limit_cycle_share: float = 0.25


@dataclass(frozen=True)
class MissionRef:
    """A mission as shipped to the workers: its parsed YAML and where it came from."""

    key: str  # short name used in run ids
    path: str
    data: dict
    sha256: str


@dataclass(frozen=True)
class Campaign:
    name: str
    description: str
    seed: int
    mode: str
    missions: tuple[MissionRef, ...]
    controllers: tuple[str, ...]
    parameters: dict[str, Dist]
    samples: int
    nominal: bool
    scenario: str | None
    duration_s: float | None
    warmup_s: float
    diverge_m: float
    physics_hz: float
    failure: FailureRules
    criteria_factor: float = 2.0
    criteria_share: float = 0.95
    source: str | None = None
    raw: dict = field(default_factory=dict, compare=False)

    # -- expansion ---------------------------------------------------------------------------------
    @property
    def grid_axes(self) -> list[tuple[str, tuple[float, ...]]]:
        return [(k, d.args) for k, d in sorted(self.parameters.items()) if d.is_grid]

    @property
    def n_grid_points(self) -> int:
        n = 1
        for _, vals in self.grid_axes:
            n *= len(vals)
        return n

    @property
    def n_samples(self) -> int:
        """Samples of the uncertainty set, the nominal point included."""
        return self.n_grid_points * self.samples + (1 if self.nominal else 0)

    @property
    def n_runs(self) -> int:
        return self.n_samples * len(self.controllers) * len(self.missions)

    def sample_indices(self) -> list[int]:
        return ([NOMINAL_SAMPLE] if self.nominal else []) + list(range(self.n_grid_points * self.samples))

    def sample_values(self, s: int) -> dict[str, float]:
        """The uncertainty values of sample ``s`` (NOMINAL_SAMPLE: the nominal point). Unset parameters are
        absent (their nominal applies)."""
        if s == NOMINAL_SAMPLE:
            return {}
        grid = self.grid_axes
        g, _ = divmod(s, self.samples)
        point: dict[str, float] = {}
        if grid:
            combos = itertools.product(*[vals for _, vals in grid])
            values = next(itertools.islice(combos, g, None))
            point = {name: float(v) for (name, _), v in zip(grid, values)}
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, s]))
        out: dict[str, float] = {}
        for name in sorted(self.parameters):  # a fixed order: draws do not depend on the file's order
            d = self.parameters[name]
            out[name] = point[name] if d.is_grid else d.sample(rng, PARAMETERS[name])
        return out

    def sample_seed(self, s: int) -> int:
        """The simulation seed (noise, gusts) of sample s: from the campaign seed and s only."""
        ss = np.random.SeedSequence([self.seed, 0x5A11, s + 1])
        return int(ss.generate_state(1, dtype=np.uint32)[0])

    def runs(self) -> list[RunSpec]:
        """Every run, in a fixed order (mission, sample, controller)."""
        out: list[RunSpec] = []
        i = 0
        for m in self.missions:
            for s in self.sample_indices():
                values = self.sample_values(s)
                seed = self.sample_seed(s)
                for c in self.controllers:
                    out.append(RunSpec(index=i, run_id=run_id(m.key, s, c), mission=m.key, sample=s,
                                       controller=c, values=values, seed=seed))
                    i += 1
        return out

    def fingerprint(self) -> str:
        """A hash of everything that determines the results (the resume check)."""
        d = {"raw": self.raw, "missions": [(m.key, m.sha256) for m in self.missions]}
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class RunSpec:
    index: int
    run_id: str
    mission: str
    sample: int
    controller: str
    values: dict[str, float]
    seed: int


def run_id(mission: str, sample: int, controller: str) -> str:
    s = "nominal" if sample == NOMINAL_SAMPLE else f"{sample:05d}"
    return f"{mission}/{s}/{controller}"


# -- loading ------------------------------------------------------------------------------------------
def resolve_campaign_path(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.exists() or p.suffix:
        return p
    cand = CAMPAIGN_DIR / f"{name_or_path}.yaml"
    return cand if cand.exists() else p


def load_campaign(path: str | Path) -> Campaign:
    """Load and validate a campaign file (a path, or a name in missions/campaigns/)."""
    p = resolve_campaign_path(path)
    try:
        data = read_yaml_text(p, "campaign file")  # bounded: size, alias expansion
    except MissionError as e:
        raise CampaignError(e.field, e.message, str(p)) from e
    return parse_campaign(data, str(p), base_dir=p.resolve().parent)


class _Reader:
    def __init__(self, data: Any, path: str, source: str | None):
        if not isinstance(data, dict):
            raise CampaignError(path or "(top level)", f"expected a mapping, got {_show(data)}", source)
        self.data, self.path, self.source = data, path, source
        self.used: set[str] = set()

    def p(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def err(self, key: str, msg: str) -> CampaignError:
        return CampaignError(self.p(key), msg, self.source)

    def raw(self, key: str, default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.data or self.data[key] is None:
            if default is ...:
                raise self.err(key, "is required")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., lo: float | None = None, hi: float | None = None,
               strict_lo: bool = False) -> float:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
            raise self.err(key, f"expected a finite number, got {_show(v)}")
        v = float(v)
        if lo is not None and (v < lo or (strict_lo and v == lo)):
            raise self.err(key, f"expected a number {'>' if strict_lo else '>='} {lo:g}, got {v:g}")
        if hi is not None and v > hi:
            raise self.err(key, f"expected a number <= {hi:g}, got {v:g}")
        return v

    def integer(self, key: str, default: Any = ..., lo: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(key, f"expected an integer, got {_show(v)}")
        if lo is not None and v < lo:
            raise self.err(key, f"expected an integer >= {lo}, got {v}")
        return v

    def string(self, key: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.err(key, f"expected a string, got {_show(v)}")
        if choices is not None and v not in choices:
            raise self.err(key, f"expected one of {', '.join(choices)}, got {v!r}")
        return v

    def boolean(self, key: str, default: Any = ...) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.err(key, f"expected true or false, got {_show(v)}")
        return v

    def string_list(self, key: str) -> list[str]:
        v = self.raw(key)
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
            raise self.err(key, f"expected a non-empty list of names, got {_show(v)}")
        if len(set(v)) != len(v):
            raise self.err(key, f"expected distinct names, got {v}")
        return v

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise self.err(extra[0], f"unknown field (known here: {', '.join(sorted(self.used))})")


def _show(v: Any) -> str:
    s = repr(v)
    return s if len(s) < 60 else s[:57] + "..."


def _parse_dist(v: Any, path: str, p: ParamDef, source: str | None) -> Dist:
    def num(x: Any, where: str) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(float(x)):
            raise CampaignError(where, f"expected a finite number, got {_show(x)}", source)
        x = float(x)
        if not p.lo <= x <= p.hi:
            raise CampaignError(where, f"expected a value in [{p.lo:g}, {p.hi:g}] {p.unit}".rstrip()
                                + f" ({p.doc}), got {x:g}", source)
        return x

    if not isinstance(v, dict):
        return Dist("fixed", (num(v, path),))
    if len(v) != 1:
        raise CampaignError(path, f"expected a number or one of {{{', '.join(DIST_KINDS)}: ...}}, got {_show(v)}",
                            source)
    kind, a = next(iter(v.items()))
    where = f"{path}.{kind}"
    if kind not in DIST_KINDS:
        raise CampaignError(where, f"unknown distribution (known: {', '.join(DIST_KINDS)})", source)
    if kind in ("uniform", "loguniform"):
        if not isinstance(a, list) or len(a) != 2:
            raise CampaignError(where, f"expected [low, high], got {_show(a)}", source)
        lo, hi = num(a[0], f"{where}[0]"), num(a[1], f"{where}[1]")
        if not hi > lo:
            raise CampaignError(where, f"expected low < high, got {_show(a)}", source)
        if kind == "loguniform" and lo <= 0:
            raise CampaignError(where, f"expected positive bounds, got {_show(a)}", source)
        return Dist(kind, (lo, hi))
    if kind == "normal":
        if not isinstance(a, list) or len(a) != 2:
            raise CampaignError(where, f"expected [mean, std], got {_show(a)}", source)
        mean = num(a[0], f"{where}[0]")
        std = a[1]
        if isinstance(std, bool) or not isinstance(std, int | float) or not std > 0:
            raise CampaignError(f"{where}[1]", f"expected a positive standard deviation, got {_show(std)}", source)
        return Dist(kind, (mean, float(std)))
    if kind == "linspace":
        if not (isinstance(a, list) and len(a) == 3 and isinstance(a[2], int) and not isinstance(a[2], bool)
                and a[2] >= 1):
            raise CampaignError(where, f"expected [low, high, count >= 1], got {_show(a)}", source)
        lo, hi = num(a[0], f"{where}[0]"), num(a[1], f"{where}[1]")
        vals = np.linspace(lo, hi, a[2]).tolist()
        return Dist("grid", tuple(float(round(x)) if p.integer else float(x) for x in vals))
    # choice, grid
    if not isinstance(a, list) or not a:
        raise CampaignError(where, f"expected a non-empty list of values, got {_show(a)}", source)
    vals = tuple(num(x, f"{where}[{i}]") for i, x in enumerate(a))
    return Dist(kind, vals)


def _mission_ref(name: str, base_dir: Path | None, where: str, source: str | None) -> MissionRef:
    cands = []
    p = Path(name)
    if base_dir is not None and not p.is_absolute():
        cands.append(base_dir / p)
        if not p.suffix:
            cands.append(base_dir / f"{name}.yaml")
    cands.append(resolve_mission_path(name))
    path = next((c for c in cands if c.is_file()), None)
    if path is None:
        known = ", ".join(sorted(x.stem for x in MISSION_DIR.glob("*.yaml")))
        raise CampaignError(where, f"no mission {name!r} (a path, or a name in missions/: {known})", source)
    try:
        data = read_yaml_text(path, "mission file")
        text = path.read_text()
    except MissionError as e:
        raise CampaignError(where, f"mission {path}: {e.message}", source) from e
    if not isinstance(data, dict):
        raise CampaignError(where, f"mission {path} is not a mapping", source)
    key = Path(name).stem
    return MissionRef(key=key, path=str(path), data=data, sha256=hashlib.sha256(text.encode()).hexdigest())


def parse_campaign(data: Any, source: str | None = None, base_dir: Path | None = None) -> Campaign:
    """Validate a parsed campaign file. Raises :class:`CampaignError` naming the first bad field."""
    r = _Reader(data, "", source)
    name = r.string("name")
    desc = r.string("description", "")
    seed = r.integer("seed", lo=0)
    mode = r.string("mode", "simulate", MODES)
    mission_names = r.string_list("missions")
    controllers = r.string_list("controllers")
    for i, c in enumerate(controllers):
        if c not in CAMPAIGN_CONTROLLERS:
            raise CampaignError(f"controllers[{i}]", f"expected one of {', '.join(CAMPAIGN_CONTROLLERS)}, got {c!r}",
                                source)
    samples = r.integer("samples", 1, lo=1)
    nominal = r.boolean("nominal", True)
    scenario = r.raw("scenario", None)
    if scenario is not None and not isinstance(scenario, str):
        raise r.err("scenario", f"expected a scenario name or path, got {_show(scenario)}")
    duration = r.number("duration_s", None, lo=0.0, strict_lo=True) if r.raw("duration_s", None) is not None \
        else None
    warmup = r.number("warmup_s", 0.0, lo=0.0, hi=600.0)
    diverge = r.number("diverge_m", 20.0, lo=0.0, strict_lo=True)
    physics_hz = r.number("physics_hz", 1000.0, lo=50.0, hi=20000.0)
    fr = _Reader(r.raw("failure", {}), "failure", source)
    d = FailureRules()
    failure = FailureRules(saturation_share=fr.number("saturation_share", d.saturation_share, lo=0.0, hi=1.0),
                           hf_rate_rad_s=fr.number("hf_rate_rad_s", d.hf_rate_rad_s, lo=0.0, strict_lo=True),
                           limit_cycle_share=fr.number("limit_cycle_share", d.limit_cycle_share, lo=0.0, hi=1.0))
    fr.done()
    cr = _Reader(r.raw("criteria", {}), "criteria", source)
    factor = cr.number("rms_factor", 2.0, lo=1.0)
    share = cr.number("share", 0.95, lo=0.0, hi=1.0)
    cr.done()
    pr = _Reader(r.raw("parameters", {}), "parameters", source)
    params: dict[str, Dist] = {}
    for key in list(pr.data):
        if key not in PARAMETERS:
            raise pr.err(key, f"unknown parameter (known: {', '.join(PARAMETERS)})")
        pdef = PARAMETERS[key]
        if mode not in pdef.modes:
            raise pr.err(key, f"only with mode: {' or '.join(pdef.modes)} ({pdef.doc}); this campaign's mode is "
                              f"{mode!r}")
        params[key] = _parse_dist(pr.raw(key), pr.p(key), pdef, source)
    pr.done()
    missions = tuple(_mission_ref(m, base_dir, f"missions[{i}]", source) for i, m in enumerate(mission_names))
    keys = [m.key for m in missions]
    if len(set(keys)) != len(keys):
        raise CampaignError("missions", f"two missions share a file name: {keys}", source)
    r.done()
    raw = {k: v for k, v in data.items() if k != "description"}
    c = Campaign(name=name, description=desc, seed=seed, mode=mode, missions=missions,
                 controllers=tuple(controllers), parameters=params, samples=samples, nominal=nominal,
                 scenario=scenario, duration_s=duration, warmup_s=warmup, diverge_m=diverge,
                 physics_hz=physics_hz, failure=failure, criteria_factor=factor, criteria_share=share,
                 source=source, raw=raw)
    if c.n_runs == 0:
        raise CampaignError("samples", "the campaign has no runs", source)
    return c
