"""Build a flight's pure components and its backend from a mission.

This is the one place that maps the mission schema onto the estimator, the controllers, the
supervisor, the mission runner and the simulator's configuration, so each of those stays
ignorant of the others.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from flightstack.core.disturbances import DisturbanceSet
from flightstack.core.errors import ConfigError
from flightstack.core.types import CommandLevel
from flightstack.runtime.backends import BackendUri
from flightstack.vehicle.model import G_STANDARD_M_S2, HUMMINGBIRD, VehicleModel, named_model

G_M_S2 = G_STANDARD_M_S2
FORCE_POINTS = ("force_x", "force_y", "force_z")
BACKEND_KIND = {
    "sim": "sim",
    "px4": "px4_companion_estimate",
    "asctec": "asctec",
    "px4dds": "px4_companion_estimate",
}
IMU_TIMEOUT_S = {"sim": 0.1, "px4": 0.2, "asctec": 0.25, "px4dds": 0.2}


def nominal_vehicle(spec: Any) -> VehicleModel:
    """The mission's nominal vehicle model (its ``vehicle:`` key: a named model, a vehicle file
    or inline values), what control, the mixer, the estimator and every backend are told.
    Never read from ``sim_backend``: on hardware the simulator is not imported at all."""
    model = getattr(spec, "vehicle_model", None)
    return model if model is not None else named_model(spec.vehicle)


def sim_config(spec: Any) -> Any:
    """SimConfig for the mission's vehicle, sensors and ``sim:`` section: the simulator's nominal
    vehicle is the mission's vehicle model (plus the plant-only terms), the true one that times
    the mismatch (``SimConfig.true_vehicle``)."""
    from sim_backend import config as sc

    cfg = sc.default_sim_config(sc.sim_vehicle(nominal_vehicle(spec)), spec.sensors)
    s = spec.sim
    kw: dict[str, Any] = {}
    if s.mismatch is not None:
        m = cfg.mismatch
        kw["mismatch"] = dataclasses.replace(
            m,
            mass_scale=1.0 + s.mismatch.mass_frac if s.mismatch.mass_frac is not None else m.mass_scale,
            inertia_scale=1.0 + s.mismatch.inertia_frac
            if s.mismatch.inertia_frac is not None
            else m.inertia_scale,
            thrust_coeff_scale=1.0 + s.mismatch.thrust_constant_frac
            if s.mismatch.thrust_constant_frac is not None
            else m.thrust_coeff_scale,
        )
    gust_tau_s = getattr(s, "gust_tau_s", None)
    if s.wind_ned_m_s is not None or s.gust_sigma_m_s is not None or gust_tau_s is not None:
        kw["wind"] = dataclasses.replace(
            cfg.wind,
            steady_ned_m_s=tuple(s.wind_ned_m_s) if s.wind_ned_m_s is not None else cfg.wind.steady_ned_m_s,
            gust_sigma_m_s=s.gust_sigma_m_s if s.gust_sigma_m_s is not None else cfg.wind.gust_sigma_m_s,
            gust_tau_s=gust_tau_s if gust_tau_s is not None else cfg.wind.gust_tau_s,
        )
    if s.ground_texture_norm is not None or s.lighting_norm is not None:
        kw["ground"] = dataclasses.replace(
            cfg.ground,
            texture=s.ground_texture_norm if s.ground_texture_norm is not None else cfg.ground.texture,
            lighting=s.lighting_norm if s.lighting_norm is not None else cfg.ground.lighting,
        )
    if s.payload_change is not None:
        kw["payload"] = sc.PayloadChange(t_s=s.payload_change.t_s, mass_kg=s.payload_change.mass_kg)
    if s.battery_sag is not None:
        kw["battery"] = dataclasses.replace(cfg.battery, enabled=bool(s.battery_sag))
    forces = tuple(d for d in spec.disturbances if d.point in FORCE_POINTS)
    if forces:
        kw["forces"] = DisturbanceSet(forces)
    return dataclasses.replace(cfg, **kw) if kw else cfg


#: margin over 1.5x the mission's fastest reference speed before the estimated speed is judged
#: impossible (blown away or diverged) [m/s]
SPEED_MARGIN_M_S = 1.5


#: a position step of d metres is flown at about this many m/s per metre (docs/missions.md: a
#: 1 m step in x peaks near 1.1 m/s with the paper gains)
STEP_SPEED_PER_M = 1.2


def reference_speeds(runner: Any, step_s: float = 0.05) -> tuple[float, float]:
    """The mission's peak horizontal and vertical speeds [m/s]: the reference's, sampled, and for
    a position step (the reference jumps) the speed the vehicle flies to follow it."""
    traj = runner.trajectory
    t_end = runner.duration_s()
    h = v = 0.0
    jump_h = jump_v = 0.0
    n = int(t_end / step_s) + 1
    prev = None
    for i in range(n):
        st = traj.sample(i * step_s)
        h = max(h, math.hypot(st[3], st[4]))
        v = max(v, abs(st[5]))
        if prev is not None:
            dh = math.hypot(st[0] - prev[0], st[1] - prev[1])
            dv = abs(st[2] - prev[2])
            # more than the reference's own motion over the sample: a jump (a step segment)
            if dh > 2.0 * step_s * max(math.hypot(st[3], st[4]), math.hypot(prev[3], prev[4])) + 0.02:
                jump_h = max(jump_h, dh)
            if dv > 2.0 * step_s * max(abs(st[5]), abs(prev[5])) + 0.02:
                jump_v = max(jump_v, dv)
        prev = st
    return max(h, STEP_SPEED_PER_M * jump_h), max(v, STEP_SPEED_PER_M * jump_v)


class Components:
    """Everything pure a flight needs, plus the small adapters the runtime calls."""

    def __init__(self, spec: Any, uri: BackendUri, *, rc: str | None = None) -> None:
        from flightstack.control.attitude import AttitudeController
        from flightstack.control.mixer import Mixer
        from flightstack.control.params import get_params, params_for_vehicle
        from flightstack.control.position import PositionController
        from flightstack.estimation.estimator import make_estimator
        from flightstack.mission.runner import MissionRunner
        from flightstack.runtime.app import ATTITUDE_RATE_HZ, POSITION_RATE_HZ
        from flightstack.safety.supervisor import Supervisor, SupervisorParams

        self.spec = spec
        c = spec.controller
        overrides = dict(c.overrides)
        params = get_params(c.params, overrides or None)
        params = dataclasses.replace(
            params,
            **{
                k: v
                for k, v in (
                    ("position_law", c.position),
                    ("attitude_law", c.attitude),
                    ("feedforward", c.feedforward),
                )
                if hasattr(params, k)
                # a set with its own feed-forward (tuned_hummingbird: full) keeps it unless the
                # mission names one; "paper" is also the key's default when the file is silent
                and not (
                    k == "feedforward"
                    and v == "paper"
                    and getattr(spec, "line_of", lambda _key: None)("controller.feedforward") is None
                )
            },
        )
        self.vehicle = nominal_vehicle(spec)
        # the set's inertia/mass-dependent gains and its limits for this vehicle (unchanged on
        # the Hummingbird every set is designed for)
        self.params = params = params_for_vehicle(params, self.vehicle)
        self.mass_kg = self.vehicle.mass_kg
        self.hover_thrust_n = self.mass_kg * self.vehicle.g
        self.position = PositionController(params, self.vehicle, 1.0 / POSITION_RATE_HZ)
        self.attitude = AttitudeController(params, self.vehicle, 1.0 / ATTITUDE_RATE_HZ)
        self.mixer = Mixer(self.vehicle)
        # PX4 ``?position=vehicle``: fly on PX4's EKF2 (LOCAL_POSITION_NED), no PX4FLOW needed
        self.uses_companion_estimate = not (
            uri.kind in ("px4", "px4dds") and uri.options.get("position") == "vehicle"
        )
        self.estimator: Any
        if self.uses_companion_estimate:
            self.estimator = make_estimator(spec.estimator.mode)
        else:
            from drivers.px4_vehicle_estimate import VehicleEstimator

            self.estimator = VehicleEstimator()
        self.runner = MissionRunner(spec, 0.0, 0.0, 0.0)
        self.runner_holding = False
        self.runner_landing = False
        self.disturbances = DisturbanceSet(tuple(d for d in spec.disturbances if d.point not in FORCE_POINTS))
        self.force_disturbances = DisturbanceSet(
            tuple(d for d in spec.disturbances if d.point in FORCE_POINTS)
        )
        self.freeze_windows = tuple((f.start_s, f.end_s) for f in spec.faults if f.name == "loop_freeze")
        g = spec.geofence
        ref_h, ref_v = reference_speeds(self.runner)
        kind = BACKEND_KIND[uri.kind]
        if uri.kind in ("px4", "px4dds") and uri.options.get("position") == "vehicle":
            kind = "px4_vehicle_estimate"
        self.supervisor_params = SupervisorParams(
            backend_kind=kind,
            # IMU staleness: the sim delivers at 500 Hz; PX4 telemetry at 100+ Hz over a link that
            # can hiccup; the AscTec LL serial path polls at ~34 Hz (a sample is normally up to
            # ~55 ms old), so a 0.1 s limit would trip on ordinary scheduling stalls there
            imu_timeout_s=IMU_TIMEOUT_S[uri.kind],
            fence_x_min_m=g.x_min_m,
            fence_x_max_m=g.x_max_m,
            fence_y_min_m=g.y_min_m,
            fence_y_max_m=g.y_max_m,
            fence_alt_max_m=g.max_altitude_m,
            # estimated speed beyond what the mission flies plus a margin: blind descent
            max_speed_m_s=1.5 * ref_h + SPEED_MARGIN_M_S,
            max_vz_m_s=1.5 * ref_v + SPEED_MARGIN_M_S,
            # in the in-process simulator only a scripted pilot can take over; without one,
            # "hand over" means a blind descent (on hardware the pilot / the vehicle's failsafe)
            manual_fallback=(uri.kind != "sim") or bool(spec.pilot),
        )
        self.supervisor = Supervisor(self.supervisor_params)
        # ``rc: optional`` (mission key or ``run --rc``): bench and SITL flights with no transmitter
        rc_policy = rc if rc is not None else getattr(spec, "rc", "required")
        if rc_policy not in ("required", "optional"):
            raise ConfigError(f"rc must be required or optional, not {rc_policy!r}", "--rc")
        if rc_policy == "optional" and uri.kind == "asctec":
            raise ConfigError(
                "rc: optional is refused on the asctec backend (its serial link needs the pilot's RC)", "rc"
            )
        self.rc_policy = rc_policy
        self.backend_has_rc = rc_policy == "required"
        #: (kind, detail) events for the runtime to log at start
        self.startup_events: list[tuple[str, str]] = (
            [("rc_optional", "warning: flying without the safety pilot's RC (rc: optional); no pilot checks")]
            if rc_policy == "optional"
            else []
        )
        self._Event = __import__("flightstack.safety.modes", fromlist=["Event"]).Event

    # ---- supervisor adapters
    def make_inputs(self, **kw: Any) -> Any:
        from flightstack.safety.supervisor import SupervisorInputs

        if not self.uses_companion_estimate:
            # position=vehicle: PX4's EKF2 fuses its own sensors and the stack reads no PX4FLOW;
            # the estimate's own health (VehicleEstimator: PX4 position fresh) stands in for them
            kw.update(flow_age_s=0.0, range_age_s=0.0, flow_quality=255)
        return SupervisorInputs(**kw)

    def prearm(self, inputs: Any) -> list[str]:
        return list(
            self.supervisor.prearm_check(
                inputs,
                mission_ok=True,
                mission_inside_fence=True,
                backend_has_rc=self.backend_has_rc,
                uses_companion_estimate=self.uses_companion_estimate,
            )
        )

    def bind_backend(self, backend: Any) -> None:
        """Connect what needs the backend's streams (``position=vehicle``: PX4's local position)."""
        bind = getattr(self.estimator, "bind", None)
        box = getattr(backend, "local_position", None)
        if bind is not None and box is not None:
            bind(box)

    def supervisor_handle(self, mt: float, name: str, detail: str = "") -> Any:
        return self.supervisor.handle(mt, self._Event[name], detail)

    def supervisor_update(self, inputs: Any) -> Any:
        return self.supervisor.update(inputs)

    def describe(self) -> dict[str, Any]:
        return {
            "control": self.params,
            "vehicle_nominal": self.vehicle,
            "estimator_mode": self.spec.estimator.mode if self.uses_companion_estimate else "vehicle",
            "rc": self.rc_policy,
            "supervisor": self.supervisor_params,
            "rates_hz": {"attitude": 500.0, "position": 100.0},
        }


def build_components(spec: Any, uri: BackendUri, *, rc: str | None = None) -> Components:
    """``rc`` overrides the mission's ``rc:`` key (``run --rc``)."""
    return Components(spec, uri, rc=rc)


def open_backend(
    spec: Any,
    uri: BackendUri,
    *,
    seed: int,
    realtime: bool,
    sim_config_hook: Any | None = None,
    signing_key: bytes | None = None,
) -> Any:
    """``sim_config_hook``: optional ``SimConfig -> SimConfig`` applied to the simulator's
    configuration (campaigns vary simulator settings no mission key names; ignored by hardware).
    ``signing_key``: MAVLink 2 signing on the PX4 backend's own link (see open_hardware_backend)."""
    if uri.kind == "sim":
        from sim_backend.backend import FaultWindow, PilotAction, SimBackend

        level = CommandLevel.ATTITUDE if uri.target == "attitude" else CommandLevel.MOTOR
        cfg = sim_config(spec)
        if sim_config_hook is not None:
            cfg = sim_config_hook(cfg)
        b = SimBackend(cfg, seed=seed, command_level=level, realtime=realtime)
        b.load_script(
            tuple(
                PilotAction(p.t_s, p.action, p.roll_norm, p.pitch_norm, p.yaw_norm, p.throttle_norm)
                for p in spec.pilot
            ),
            tuple(FaultWindow.from_spec(f) for f in spec.faults if f.name != "loop_freeze"),
        )
        return b
    vehicle = nominal_vehicle(spec)
    if uri.kind == "px4dds":
        return open_px4dds_backend(uri, vehicle)
    return open_hardware_backend(uri, vehicle.mass_kg, signing_key=signing_key, vehicle=vehicle)


def open_px4dds_backend(uri: BackendUri, vehicle: Any) -> Any:
    """PX4 thrust-and-torque over uXRCE-DDS; ``vehicle`` is the nominal model (the N / N m map)."""
    try:
        from drivers.px4dds_backend import Px4DdsBackend
    except ImportError as exc:
        raise ConfigError(
            f"the px4dds backend needs cyclonedds (pip install -e '.[px4dds]'): {exc}", "--backend"
        ) from None
    opts = uri.options  # validated by parse_backend_uri
    names = ("watchdog_timeout_s", "link_timeout_s")
    timeouts: dict[str, Any] = {k: float(opts[k]) for k in names if k in opts}
    return Px4DdsBackend(
        uri.target,
        domain_id=int(opts["domain"]),
        namespace=opts.get("namespace", ""),
        position_source=opts.get("position", "companion"),
        mass_kg=vehicle.mass_kg,
        arm_length_m=vehicle.arm_length_m,
        thrust_coeff_n_s2=vehicle.thrust_coeff_n_s2,
        moment_coeff_nm_s2=vehicle.moment_coeff_nm_s2,
        rotor_speed_max_rad_s=vehicle.rotor_speed_max_rad_s,
        **timeouts,
    )


def open_hardware_backend(
    uri: BackendUri,
    mass_kg: float,
    *,
    signing_key: bytes | None = None,
    vehicle: VehicleModel | None = None,
) -> Any:
    """PX4 or AscTec backend for ``uri``; ``mass_kg`` is the nominal mass (thrust scaling) and
    ``vehicle`` the nominal model (PX4 DDS's newton map; default: the Hummingbird model).
    ``signing_key`` (32 bytes): the PX4 backend's pymavlink link to the vehicle (router and
    watchdog) signs everything it sends, re-signs MAVSDK's frames and accepts only signed ones
    (MAVSDK 4.x itself cannot sign); the AscTec serial protocol has no signing (ignored)."""
    if uri.kind == "px4dds":  # DDS has no MAVLink signing (its parameter reads are read-only)
        return open_px4dds_backend(uri, vehicle if vehicle is not None else HUMMINGBIRD)
    if uri.kind == "px4":
        from drivers.px4_backend import Px4Backend

        opts = uri.options  # validated by parse_backend_uri
        # only the timeouts the URI names: the others keep Px4Backend's defaults
        timeouts: dict[str, Any] = {
            k: float(opts[k]) for k in ("watchdog_timeout_s", "link_timeout_s") if k in opts
        }
        return Px4Backend(
            uri.target,
            position_source=opts.get("position", "companion"),
            mass_kg=mass_kg,
            signing_key=signing_key,
            **timeouts,
        )
    if uri.kind == "asctec":
        from drivers.asctec_backend import AsctecBackend

        mode = uri.options.get("mode", "ll")
        baud = int(uri.options.get("baud", "57600" if mode == "ll" else "921600"))
        return AsctecBackend(uri.target, mode=mode, baud=baud, mass_kg=mass_kg)
    raise ConfigError(f"unknown backend {uri.kind!r}", "--backend")


def open_backend_for_probe(uri: BackendUri, *, signing_key: bytes | None = None) -> Any:
    if uri.kind == "sim":
        from sim_backend.backend import SimBackend
        from sim_backend.config import default_sim_config

        level = CommandLevel.ATTITUDE if uri.target == "attitude" else CommandLevel.MOTOR
        return SimBackend(default_sim_config(), seed=0, command_level=level)
    # probe commands nothing: the Hummingbird model's mass only sets the (unused) thrust scale
    return open_hardware_backend(uri, HUMMINGBIRD.mass_kg, signing_key=signing_key)


def open_flow_source(
    url: str,
    *,
    system_id: int | None = None,
    component_id: int | None = None,
    signing_key: bytes | None = None,
) -> Any:
    """The PX4FLOW MAVLink source on ``url`` (it binds the address the URL names). With
    ``system_id``/``component_id`` it accepts only frames from that sender (the rest counted as
    ``other_system``); with ``signing_key`` only MAVLink 2 frames signed with it (docs/deploy.md)."""
    from drivers.px4flow_mavlink import Px4FlowMavlinkSource

    def clock() -> float:
        import asyncio

        return asyncio.get_running_loop().time()

    return Px4FlowMavlinkSource(
        url, clock, system_id=system_id, component_id=component_id, signing_key=signing_key
    )


__all__ = ["Components", "build_components", "open_backend", "open_flow_source", "sim_config"]
