"""Campaign files: YAML -> a validated :class:`Campaign`, and each flight's sample.

A campaign names one or more base missions, distributions over parameters, a sampling method
and a sample count (docs/robustness.md is the reference of every key). Flight ``index`` of a
campaign is fully determined by the campaign's hash (its file and its base missions' bytes)
and the index: :meth:`Campaign.sample` rebuilds it anywhere (a worker, ``sweep replay``).

Layout of the flights: the full grid of every ``grid:`` parameter is crossed with the base
missions ("cells"), and each random draw ``s`` (Sobol, Latin hypercube or plain Monte Carlo
over the other parameters) is flown in every cell, with the same simulator seed: flight
``index = s * cells + cell``. So the first flights already cover every cell, and cells are
compared on common random numbers (the same true vehicles, winds and sensor noise), which
makes a difference between, say, two estimators a paired comparison.

Parameters map onto mission keys wherever the mission schema has one (the sample's mission is
built as data and validated by the normal mission loader); the others are simulator settings
applied to the :class:`~sim_backend.config.SimConfig` by :func:`apply_sim_overrides`.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import hashlib
import math
import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from flightstack.core.errors import ConfigError
from flightstack.mission.yamlsafe import (
    TAG_BOOL,
    TAG_FLOAT,
    TAG_INT,
    TAG_MAP,
    TAG_NULL,
    TAG_SEQ,
    Value,
    read_document,
)

MAX_FLIGHTS = 1_000_000  # a campaign above this is a typo (or a grid that multiplies out)
MAX_SAMPLES = MAX_FLIGHTS
MAX_MISSIONS = 100
MAX_PARAMETERS = 100
MAX_CHOICES = 1000
DEFAULT_FLIGHT_MARGIN_S = 20.0  # a flight may overrun its nominal end by this before "timeout"
DEFAULT_KEEP_WORST = 10
SAMPLINGS = ("sobol", "lhs", "random")
DISTRIBUTIONS = ("uniform", "normal", "log_uniform", "choice", "grid", "value")
KEYS = ("name", "description", "missions", "base_seed", "samples", "sampling", "parameters",
        "flight_margin_s", "keep_logs")  # fmt: skip
KEEP_KEYS = ("failures", "worst")
NONE_FAULT = "none"


# ============================================================================ parameters


@dataclass(frozen=True, slots=True)
class ParamDef:
    """A campaign parameter: where it lands and what it means.

    ``target``: ``mission`` (``path``: dotted mission key), ``sim`` (simulator setting, applied
    by :func:`apply_sim_overrides`), or a group the mission builder assembles (``wind``,
    ``fault``, ``side_force``, ``payload``). ``categorical``: takes names, not numbers.
    """

    name: str
    target: str
    doc: str
    path: str = ""
    categorical: bool = False


_P = ParamDef
REGISTRY: dict[str, ParamDef] = {
    p.name: p
    for p in (
        # ---- the true vehicle (plant vs the controllers' nominal model)
        _P("mass_frac", "mission", "true mass vs nominal, relative", "sim.mismatch.mass_frac"),
        _P("inertia_frac", "mission", "true inertia vs nominal (3 axes)", "sim.mismatch.inertia_frac"),
        _P("thrust_constant_frac", "mission", "true rotor thrust constant vs nominal",
           "sim.mismatch.thrust_constant_frac"),
        _P("moment_constant_frac", "sim", "true rotor drag-moment constant vs nominal"),
        _P("motor_tau_frac", "sim", "true motor time constants (up and down) vs the profile's"),
        # ---- sensors
        _P("sensor_noise_scale", "sim", "every sensor's white-noise sigma x this"),
        _P("sensor_bias_scale", "sim", "every sensor's turn-on bias and bias walk x this"),
        _P("imu_latency_s", "sim", "IMU sample latency [s]"),
        _P("flow_latency_s", "sim", "PX4FLOW sample latency [s]"),
        _P("sonar_latency_s", "sim", "sonar sample latency [s]"),
        _P("floor_texture_norm", "mission", "floor texture under the flow camera", "sim.ground_texture_norm"),
        _P("lighting_norm", "mission", "lighting, 0..1", "sim.lighting_norm"),
        # ---- environment
        _P("wind_north_m_s", "wind", "steady wind, north component [m/s]"),
        _P("wind_east_m_s", "wind", "steady wind, east component [m/s]"),
        _P("wind_down_m_s", "wind", "steady wind, down component [m/s]"),
        _P("gust_sigma_m_s", "mission", "gust sigma per axis [m/s]", "sim.gust_sigma_m_s"),
        _P("gust_tau_s", "sim", "gust correlation time [s]"),
        _P("side_force_n", "side_force", "east (NED y) step force on the body [N]"),
        _P("side_force_start_s", "side_force", "side force start, mission time [s] (default 5)"),
        _P("side_force_duration_s", "side_force", "side force duration [s] (default: to the end)"),
        _P("payload_mass_kg", "payload", "mass picked up (> 0) or dropped (< 0) [kg]"),
        _P("payload_t_s", "payload", "payload change time, mission time [s] (default 5)"),
        _P("battery_sag", "mission", "battery voltage sag on/off (choice of true/false)", "sim.battery_sag",
           categorical=True),
        # ---- faults
        _P("fault", "fault", "fault kind (a mission faults: name) or 'none'", categorical=True),
        _P("fault_start_s", "fault", "fault start, mission time [s] (default 5)"),
        _P("fault_duration_s", "fault", "fault duration [s] (default 2)"),
        _P("fault_value", "fault", "the fault's optional value (kinds that take one)"),
        _P("fault_motor", "fault", "the motor (1..4) of a motor fault"),
        # ---- estimator, control law, parameter set
        _P("estimator", "mission", "estimator mode (paper | fused)", "estimator.mode", categorical=True),
        _P("position_law", "mission", "position loop law", "controller.position", categorical=True),
        _P("attitude_law", "mission", "attitude loop law", "controller.attitude", categorical=True),
        _P("param_set", "mission", "controller parameter set", "controller.params", categorical=True),
        _P("feedforward", "mission", "position feed-forward (paper | physical)", "controller.feedforward",
           categorical=True),
    )
}  # fmt: skip
GENERIC_MISSION = "mission."  # mission.<dotted key>: any mission key (the loader checks it)
GENERIC_SIM = "simconfig."  # simconfig.<field>[.<field>]: any numeric SimConfig field


# ============================================================================ distributions


@dataclass(frozen=True, slots=True)
class Distribution:
    """One parameter's distribution. ``grid``/``value`` use no random dimension."""

    name: str  # parameter name
    kind: str  # one of DISTRIBUTIONS
    args: tuple[Any, ...]
    line: int = 0

    @property
    def random(self) -> bool:
        return self.kind in ("uniform", "normal", "log_uniform", "choice")

    def draw(self, u: float) -> Any:
        """The value at quantile ``u`` in [0, 1)."""
        a = self.args
        if self.kind == "uniform":
            return float(a[0] + u * (a[1] - a[0]))
        if self.kind == "log_uniform":
            return float(math.exp(math.log(a[0]) + u * (math.log(a[1]) - math.log(a[0]))))
        if self.kind == "normal":
            from scipy.stats import norm

            mean, sigma, lo, hi = a
            x = float(mean + sigma * norm.ppf(min(max(u, 1e-12), 1.0 - 1e-12)))
            return min(max(x, lo), hi)
        if self.kind == "choice":
            return a[min(int(u * len(a)), len(a) - 1)]
        raise AssertionError(self.kind)

    def describe(self) -> str:
        a = self.args
        if self.kind in ("uniform", "log_uniform"):
            return f"{self.kind} [{a[0]:g}, {a[1]:g}]"
        if self.kind == "normal":
            clip = "" if (a[2] == -math.inf and a[3] == math.inf) else f", clipped to [{a[2]:g}, {a[3]:g}]"
            return f"normal mean {a[0]:g} sigma {a[1]:g}{clip}"
        return f"{self.kind} {', '.join(_fmt(v) for v in a)}"


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v).lower() if isinstance(v, bool) else str(v)


def _scalar_data(v: Value) -> Any:
    """A YAML scalar as plain data (numbers, strings, booleans)."""
    n = v.node
    if n.tag == TAG_BOOL:
        return v.boolean()
    if n.tag == TAG_INT:
        return v.integer()
    if n.tag == TAG_FLOAT or (n.tag != TAG_NULL and getattr(n, "style", None) is None and _floaty(n.value)):
        return v.number()
    if n.tag == TAG_NULL:
        raise v.error("expected a value, got nothing (null)")
    return v.string()


def _floaty(text: Any) -> bool:
    try:
        float(str(text))
    except ValueError:
        return False
    return True


def _pair(v: Value, what: str, *, positive: bool = False) -> tuple[float, float]:
    items = v.sequence(min_len=2, max_len=2) if v.is_sequence else None
    if items is None:
        raise v.error(f"{what} takes [low, high]")
    lo = items[0].number(lo=0.0, lo_open=True) if positive else items[0].number()
    hi = items[1].number()
    if not hi > lo:
        raise items[1].error(f"high ({hi:g}) must be above low ({lo:g})")
    return lo, hi


def parse_distribution(name: str, v: Value, pdef: ParamDef | None) -> Distribution:
    if not v.is_mapping:
        raise v.error(
            f"expected a distribution, one of {', '.join(DISTRIBUTIONS)} (e.g. {{uniform: [0.5, 0.7]}}), "
            f"got {v.describe()}"
        )
    m = v.mapping(None)
    if len(m.values) != 1:
        raise v.error(f"give exactly one distribution ({', '.join(DISTRIBUTIONS)})")
    kind, dv = next(iter(m.values.items()))
    if kind not in DISTRIBUTIONS:
        hint = difflib.get_close_matches(kind, DISTRIBUTIONS, n=1, cutoff=0.5)
        tip = f" (did you mean '{hint[0]}'?)" if hint else ""
        raise dv.error(f"unknown distribution {kind!r}; one of {', '.join(DISTRIBUTIONS)}{tip}")
    categorical = pdef is not None and pdef.categorical
    if categorical and kind in ("uniform", "normal", "log_uniform"):
        raise dv.error(f"{name} takes names: use choice, grid or value, not {kind}")
    args: tuple[Any, ...]
    if kind == "uniform":
        args = _pair(dv, "uniform")
    elif kind == "log_uniform":
        args = _pair(dv, "log_uniform", positive=True)
    elif kind == "normal":
        nm = dv.mapping(("mean", "sigma", "low", "high"), "normal: {mean, sigma[, low, high]}")
        mean = nm.require("mean").number()
        sigma = nm.require("sigma").number(lo=0.0, lo_open=True)
        lo = nm.get("low")
        hi = nm.get("high")
        lo_f = -math.inf if lo is None else lo.number()
        hi_f = math.inf if hi is None else hi.number()
        if not hi_f > lo_f:
            raise (hi or dv).error("high must be above low")
        args = (mean, sigma, lo_f, hi_f)
    elif kind == "value":
        args = (_scalar_data(dv),)
    else:  # choice, grid
        items = dv.sequence(min_len=1, max_len=MAX_CHOICES)
        args = tuple(_scalar_data(i) for i in items)
        if kind == "grid" and len(set(map(repr, args))) != len(args):
            raise dv.error("grid lists a value twice (a choice may repeat a value to weight it)")
    if not categorical and kind in ("choice", "grid", "value") and pdef is not None:
        bad = [a for a in args if isinstance(a, bool) or not isinstance(a, (int, float))]
        if bad and pdef.target not in ("mission",) and pdef.name != "fault":
            raise dv.error(f"{name} takes numbers, got {bad[0]!r}")
    return Distribution(name=name, kind=kind, args=args, line=dv.line)


def _lookup(name: str, v: Value) -> ParamDef:
    if name in REGISTRY:
        return REGISTRY[name]
    if name.startswith(GENERIC_MISSION) and len(name) > len(GENERIC_MISSION):
        return ParamDef(name, "mission", "mission key", name[len(GENERIC_MISSION) :])
    if name.startswith(GENERIC_SIM) and len(name) > len(GENERIC_SIM):
        _sim_field_path(name[len(GENERIC_SIM) :], v)  # must exist now
        return ParamDef(name, "sim", "simulator setting")
    hint = difflib.get_close_matches(name, list(REGISTRY), n=1, cutoff=0.6)
    tip = f"did you mean '{hint[0]}'? " if hint else ""
    raise v.error(
        f"unknown parameter {name!r}; {tip}known: {', '.join(REGISTRY)}, or mission.<key> / "
        "simconfig.<field> (docs/robustness.md)"
    )


def _sim_field_path(path: str, v: Value | None) -> list[str]:
    """Check that ``path`` names a numeric field of SimConfig (through nested dataclasses)."""
    from sim_backend.config import SimConfig, default_sim_config

    obj: Any = default_sim_config()
    parts = path.split(".")
    cls: Any = SimConfig
    for i, p in enumerate(parts):
        names = [f.name for f in dataclasses.fields(cls)] if dataclasses.is_dataclass(cls) else []
        if p not in names:
            where = "SimConfig" + "".join("." + q for q in parts[:i])
            hint = difflib.get_close_matches(p, names, n=1, cutoff=0.6)
            tip = f" (did you mean '{hint[0]}'?)" if hint else ""
            msg = f"the simulator has no setting {where}.{p}{tip}"
            raise v.error(msg) if v is not None else ConfigError(msg, "simconfig")
        obj = getattr(obj, p)
        cls = type(obj)
    if isinstance(obj, bool) or not isinstance(obj, (int, float)):
        msg = f"simconfig.{path} is not a number (it is a {type(obj).__name__})"
        raise v.error(msg) if v is not None else ConfigError(msg, "simconfig")
    return parts


# ============================================================================ the campaign


@dataclass(frozen=True, slots=True)
class BaseMission:
    path: str  # as named in the campaign (relative to it)
    name: str  # the mission's own name
    text: str  # the file's text (hashed; replay rebuilds from it)
    data: dict[str, Any]  # the mission as plain data
    nominal_s: float  # nominal duration (take-off to landing reference on the ground)


@dataclass(frozen=True, slots=True)
class Sample:
    """Everything one flight needs; rebuilt from (campaign, index) alone."""

    index: int
    draw: int  # the random draw s
    cell: int  # grid cell x mission
    mission: str  # base mission name
    seed: int  # simulator seed
    params: dict[str, Any]  # parameter name -> value
    mission_yaml: str  # the sample's mission, validated by the mission loader
    sim_overrides: tuple[tuple[str, Any], ...]
    max_duration_s: float


@dataclass(frozen=True, slots=True)
class Campaign:
    name: str
    description: str
    path: str
    text: str
    sha256: str
    missions: tuple[BaseMission, ...]
    base_seed: int
    samples: int  # random draws
    sampling: str
    distributions: tuple[Distribution, ...]
    flight_margin_s: float
    keep_failures: bool
    keep_worst: int

    @property
    def grid(self) -> tuple[Distribution, ...]:
        return tuple(d for d in self.distributions if d.kind == "grid")

    @property
    def random_dists(self) -> tuple[Distribution, ...]:
        return tuple(d for d in self.distributions if d.random)

    @property
    def cells(self) -> int:
        n = len(self.missions)
        for d in self.grid:
            n *= len(d.args)
        return n

    @property
    def total(self) -> int:
        return self.samples * self.cells

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.distributions)

    def cell_values(self, cell: int) -> tuple[BaseMission, dict[str, Any]]:
        """The base mission and grid values of ``cell`` (missions vary fastest)."""
        m = cell % len(self.missions)
        rest = cell // len(self.missions)
        vals: dict[str, Any] = {}
        for d in self.grid:
            vals[d.name] = d.args[rest % len(d.args)]
            rest //= len(d.args)
        return self.missions[m], vals

    def unit_draw(self, s: int) -> np.ndarray:
        """Quantiles in [0, 1) for draw ``s`` over the random parameters (file order)."""
        dims = len(self.random_dists)
        if dims == 0:
            return np.zeros(0)
        if self.sampling == "random":
            rng = np.random.default_rng(np.random.SeedSequence([self.base_seed, 1, s]))
            return rng.random(dims)
        return _design(self.sampling, dims, self.samples, self.base_seed)[s]

    def sample(self, index: int) -> Sample:
        if not 0 <= index < self.total:
            raise ConfigError(f"index {index} is outside the campaign (0..{self.total - 1})", "INDEX")
        s, cell = divmod(index, self.cells)
        base, params = self.cell_values(cell)
        u = self.unit_draw(s)
        for d, q in zip(self.random_dists, u, strict=True):
            params[d.name] = d.draw(float(q))
        for d in self.distributions:
            if d.kind == "value":
                params[d.name] = d.args[0]
        ordered = {n: params[n] for n in self.param_names}
        data, overrides = build_mission_data(base, ordered)
        seed = int(np.random.SeedSequence([self.base_seed, 2, s]).generate_state(1, dtype=np.uint32)[0])
        return Sample(
            index=index,
            draw=s,
            cell=cell,
            mission=base.name,
            seed=seed,
            params=ordered,
            mission_yaml=yaml.safe_dump(data, sort_keys=False),
            sim_overrides=overrides,
            max_duration_s=base.nominal_s + self.flight_margin_s,
        )


_DESIGNS: dict[tuple[str, int, int, int], np.ndarray] = {}


def _design(method: str, dims: int, n: int, seed: int) -> np.ndarray:
    """The whole QMC design (n x dims), cached: Sobol and LHS points are defined as a set."""
    key = (method, dims, n, seed)
    if key not in _DESIGNS:
        import warnings

        from scipy.stats import qmc

        engine: Any
        if method == "sobol":
            engine = qmc.Sobol(d=dims, scramble=True, seed=seed)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # balance warning for n not a power of 2: fine
                pts = engine.random(n)
        else:
            engine = qmc.LatinHypercube(d=dims, seed=seed)
            pts = engine.random(n)
        _DESIGNS.clear()
        _DESIGNS[key] = np.asarray(pts, dtype=float)
    return _DESIGNS[key]


# ============================================================================ building a sample


def _set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set a dotted mission key, creating mappings; ``controller.overrides.<axis.param>`` keeps
    its dotted tail as one key (override names contain a dot)."""
    if path.startswith("controller.overrides."):
        ctl = data.setdefault("controller", {})
        ctl.setdefault("overrides", {})[path[len("controller.overrides.") :]] = value
        return
    parts = path.split(".")
    node = data
    for p in parts[:-1]:
        nxt = node.get(p)
        if not isinstance(nxt, dict):
            nxt = {}
            node[p] = nxt
        node = nxt
    node[parts[-1]] = value


def build_mission_data(
    base: BaseMission, params: dict[str, Any]
) -> tuple[dict[str, Any], tuple[tuple[str, Any], ...]]:
    """The sample's mission as data, plus the simulator overrides no mission key covers."""
    data = copy.deepcopy(base.data)
    overrides: list[tuple[str, Any]] = []
    wind: dict[int, float] = {}
    for name, value in params.items():
        p = REGISTRY.get(name) or (
            ParamDef(name, "mission", "", name[len(GENERIC_MISSION) :])
            if name.startswith(GENERIC_MISSION)
            else ParamDef(name, "sim", "")
        )
        if p.target == "mission":
            _set_path(data, p.path, value)
        elif p.target == "sim":
            overrides.append((name, value))
        elif p.target == "wind":
            wind[("wind_north_m_s", "wind_east_m_s", "wind_down_m_s").index(name)] = float(value)
    if wind:
        sim = data.setdefault("sim", {})
        w = list(sim.get("wind_ned_m_s") or [0.0, 0.0, 0.0])
        for i, x in wind.items():
            w[i] = x
        sim["wind_ned_m_s"] = w
    if "fault" in params and params["fault"] != NONE_FAULT:
        start = float(params.get("fault_start_s", 5.0))
        fault: dict[str, Any] = {
            "name": params["fault"],
            "start_s": start,
            "end_s": start + float(params.get("fault_duration_s", 2.0)),
        }
        if "fault_value" in params:
            fault["value"] = params["fault_value"]
        if "fault_motor" in params:
            fault["motor"] = int(params["fault_motor"])
        data["faults"] = [*(data.get("faults") or []), fault]
    if "side_force_n" in params:
        start = float(params.get("side_force_start_s", 5.0))
        dist: dict[str, Any] = {
            "name": "campaign_side_force",
            "point": "force_y",
            "kind": "step",
            "start_s": start,
            "magnitude_n": float(params["side_force_n"]),
        }
        if "side_force_duration_s" in params:
            dist["end_s"] = start + float(params["side_force_duration_s"])
        data["disturbances"] = [*(data.get("disturbances") or []), dist]
    if "payload_mass_kg" in params:
        data.setdefault("sim", {})["payload_change"] = {
            "t_s": float(params.get("payload_t_s", 5.0)),
            "mass_kg": float(params["payload_mass_kg"]),
        }
    return data, tuple(overrides)


_NOISE_FIELDS = ("attitude_noise_rad", "rate_noise_rad_s", "accel_noise_m_s2", "flow_noise_rad_s",
                 "flow_gyro_noise_rad_s", "sonar_noise_m", "battery_noise_v")  # fmt: skip
_BIAS_FIELDS = ("attitude_bias_sigma_rad", "attitude_walk_rad_s_sqrt_s", "rate_bias_sigma_rad_s",
                "rate_bias_walk_rad_s_sqrt_s", "accel_bias_sigma_m_s2", "accel_bias_walk_m_s2_sqrt_s",
                "flow_gyro_bias_sigma_rad_s")  # fmt: skip


def _replace_path(obj: Any, parts: Sequence[str], value: Any) -> Any:
    if len(parts) == 1:
        cur = getattr(obj, parts[0])
        v = (
            int(value)
            if isinstance(cur, int) and not isinstance(cur, bool) and float(value).is_integer()
            else value
        )
        return dataclasses.replace(obj, **{parts[0]: v})
    return dataclasses.replace(obj, **{parts[0]: _replace_path(getattr(obj, parts[0]), parts[1:], value)})


def apply_sim_overrides(cfg: Any, overrides: Sequence[tuple[str, Any]]) -> Any:
    """The SimConfig with a sample's simulator settings applied (``dataclasses.replace``)."""
    for name, value in overrides:
        x = float(value)
        if name == "moment_constant_frac":
            cfg = dataclasses.replace(
                cfg, mismatch=dataclasses.replace(cfg.mismatch, moment_coeff_scale=1.0 + x)
            )
        elif name == "motor_tau_frac":
            v = cfg.vehicle
            cfg = dataclasses.replace(
                cfg,
                vehicle=dataclasses.replace(
                    v,
                    motor_tau_up_s=v.motor_tau_up_s * (1.0 + x),
                    motor_tau_down_s=v.motor_tau_down_s * (1.0 + x),
                ),
            )
        elif name in ("sensor_noise_scale", "sensor_bias_scale"):
            s = cfg.sensors
            names = _NOISE_FIELDS if name == "sensor_noise_scale" else _BIAS_FIELDS
            cfg = dataclasses.replace(
                cfg, sensors=dataclasses.replace(s, **{f: getattr(s, f) * x for f in names})
            )
        elif name in ("imu_latency_s", "flow_latency_s", "sonar_latency_s"):
            cfg = dataclasses.replace(cfg, sensors=dataclasses.replace(cfg.sensors, **{name: x}))
        elif name == "gust_tau_s":
            cfg = dataclasses.replace(cfg, wind=dataclasses.replace(cfg.wind, gust_tau_s=x))
        elif name.startswith(GENERIC_SIM):
            cfg = _replace_path(cfg, _sim_field_path(name[len(GENERIC_SIM) :], None), value)
        else:
            raise ConfigError(f"no simulator setting for parameter {name!r}", "campaign")
    return cfg


def sim_hook(overrides: Sequence[tuple[str, Any]]) -> Callable[[Any], Any] | None:
    if not overrides:
        return None
    frozen = tuple(overrides)
    return lambda cfg: apply_sim_overrides(cfg, frozen)


# ============================================================================ loading


def _plain(v: Value) -> Any:
    """A validated YAML tree as plain data (aliases expanded)."""
    n = v.node
    if n.tag == TAG_MAP:
        return {k: _plain(x) for k, x in v.mapping(None).values.items()}
    if n.tag == TAG_SEQ:
        return [_plain(x) for x in v.sequence()]
    if n.tag == TAG_NULL:
        return None
    return _scalar_data(v)


def campaign_hash(text: str, mission_texts: Sequence[str]) -> str:
    h = hashlib.sha256(b"flightstack-campaign-1\0" + text.encode())
    for t in mission_texts:
        h.update(b"\0" + t.encode())
    return h.hexdigest()


def load_campaign(path: str | Path, *, mission_texts: dict[str, str] | None = None) -> Campaign:
    """Read and validate a campaign file (and its base missions) without flying anything.

    ``mission_texts``: base-mission texts by the name the campaign gives (``sweep replay`` and
    ``--resume`` use the copies saved in the campaign's directory, so a later edit of a
    mission file cannot change what an index means).
    """
    from flightstack.mission.schema import load_mission, nominal_trajectory
    from flightstack.mission.trajectory import ground_contact_time

    root = read_document(path)
    src = Path(path)
    text = src.read_text(encoding="utf-8-sig")
    m = root.mapping(KEYS, "campaign keys")
    nv = m.require("name", "a short campaign name")
    name = nv.string(max_len=100)
    dv = m.get("description")
    missions_v = m.require("missions", "a list of base mission files (relative to this file)")
    items = missions_v.sequence(min_len=1, max_len=MAX_MISSIONS)
    missions: list[BaseMission] = []
    for it in items:
        rel = it.string(max_len=1000)
        mpath = (src.parent / rel) if not os.path.isabs(rel) else Path(rel)
        if mission_texts is not None and rel in mission_texts:
            mtext = mission_texts[rel]
            spec, mroot = _load_mission_text(mtext, str(mpath))
        else:
            try:
                spec = load_mission(mpath)
            except ConfigError as exc:
                if "cannot read" in str(exc):
                    raise it.error(f"base mission {rel!r}: cannot read {mpath}") from None
                raise
            mroot = read_document(mpath)
            mtext = mpath.read_text(encoding="utf-8-sig")
        nominal = ground_contact_time(nominal_trajectory(spec))
        missions.append(
            BaseMission(path=rel, name=spec.name, text=mtext, data=_plain(mroot), nominal_s=nominal)
        )
    if len({bm.path for bm in missions}) != len(missions):
        raise missions_v.error("a base mission is listed twice")
    seed_v = m.get("base_seed")
    base_seed = 0 if seed_v is None else seed_v.integer(lo=0, hi=2**32 - 1)
    pv = m.get("parameters")
    dists: list[Distribution] = []
    if pv is not None:
        pm = pv.mapping(None, "parameters: name -> distribution")
        if len(pm.values) > MAX_PARAMETERS:
            raise pv.error(f"at most {MAX_PARAMETERS} parameters")
        for pname, val in pm.values.items():
            pdef = _lookup(pname, val)
            dists.append(parse_distribution(pname, val, pdef))
    names = {d.name for d in dists}
    for group, head in (("fault", "fault"), ("side_force", "side_force_n"), ("payload", "payload_mass_kg")):
        members = [d for d in dists if REGISTRY.get(d.name, ParamDef("", "", "")).target == group]
        if members and head not in names:
            raise pv.error(f"{members[0].name} needs {head} among the parameters")  # type: ignore[union-attr]
    sampling_v = m.get("sampling")
    sampling = "sobol" if sampling_v is None else sampling_v.string(SAMPLINGS)
    has_random = any(d.random for d in dists)
    sv = m.get("samples")
    if sv is None:
        if has_random:
            raise root.error("missing: samples (how many random draws of the parameters)")
        samples = 1
    else:
        if sv.node.tag == TAG_INT and str(sv.node.value).lstrip().startswith("-"):
            raise sv.error("samples must be a positive integer (got a negative count)")
        samples = sv.integer(lo=1, hi=MAX_SAMPLES)
    cells = len(missions)
    for d in dists:
        if d.kind == "grid":
            cells *= len(d.args)
            if cells * samples > MAX_FLIGHTS:
                break
    total = cells * samples
    if total > MAX_FLIGHTS:
        grid_txt = " x ".join(str(len(d.args)) for d in dists if d.kind == "grid")
        raise root.error(
            f"the campaign multiplies out to {_big(len(missions), dists, samples)} flights "
            f"({len(missions)} mission(s) x grid {grid_txt or '1'} x {samples} samples), above the "
            f"{MAX_FLIGHTS:,} a campaign may have"
        )
    mv = m.get("flight_margin_s")
    margin = DEFAULT_FLIGHT_MARGIN_S if mv is None else mv.number(lo=0.0, lo_open=True, hi=600.0, unit="s")
    keep_failures, keep_worst = True, DEFAULT_KEEP_WORST
    kv = m.get("keep_logs")
    if kv is not None:
        km = kv.mapping(KEEP_KEYS, "keep_logs: {failures, worst}")
        if "failures" in km:
            keep_failures = km.require("failures").boolean()
        if "worst" in km:
            keep_worst = km.require("worst").integer(lo=0, hi=10_000)
    mission_texts_used = [bm.text for bm in missions]
    return Campaign(
        name=name,
        description="" if dv is None else dv.string(max_len=10_000),
        path=str(path),
        text=text,
        sha256=campaign_hash(text, mission_texts_used),
        missions=tuple(missions),
        base_seed=base_seed,
        samples=samples,
        sampling=sampling,
        distributions=tuple(dists),
        flight_margin_s=margin,
        keep_failures=keep_failures,
        keep_worst=keep_worst,
    )


def _big(n_missions: int, dists: Sequence[Distribution], samples: int) -> str:
    n = n_missions * samples
    for d in dists:
        if d.kind == "grid":
            n *= len(d.args)
    return f"{n:,}" if n < 10**12 else f"{n:.2e}"


def _load_mission_text(text: str, name: str) -> tuple[Any, Value]:
    """Validate mission text with the normal loader (through a temporary file named ``name``)."""
    from flightstack.mission.schema import parse_mission

    with tempfile.TemporaryDirectory(prefix="fs-sweep-") as td:
        p = Path(td) / "mission.yaml"
        p.write_text(text, encoding="utf-8")
        root = read_document(p)
        root.src.name = name
        return parse_mission(root), root


def validate_sample(c: Campaign, sample: Sample) -> Any:
    """The sample's mission through the mission loader, its controller parameters and simulator
    overrides checked; a problem is a one-line ConfigError naming the campaign and index."""
    from flightstack.control.params import get_params

    where = f"{c.path}: flight {sample.index} ({_short(sample.params)})"
    try:
        spec, _ = _load_mission_text(sample.mission_yaml, f"{c.path}[{sample.index}]")
        get_params(spec.controller.params, dict(spec.controller.overrides) or None)
        if sample.sim_overrides:
            from flightstack.runtime.build import sim_config

            apply_sim_overrides(sim_config(spec), sample.sim_overrides)
    except ConfigError as exc:
        raise ConfigError(str(exc), where) from None
    return spec


def _short(params: dict[str, Any]) -> str:
    return ", ".join(f"{k}={_fmt(v)}" for k, v in list(params.items())[:6]) or "no parameters"


def validate_campaign(c: Campaign, indices: Sequence[int] | None = None) -> None:
    """Validate every sample (or ``indices``) before anything flies."""
    for i in range(c.total) if indices is None else indices:
        validate_sample(c, c.sample(i))
