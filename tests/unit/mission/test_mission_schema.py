"""Mission schema: good files give the right SI values; each class of bad file gives one line
``FILE:LINE: KEY: problem`` (and ``flightstack check`` exits 2)."""

from __future__ import annotations

import io
import math
import re
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.mission import limits as L
from flightstack.mission.check import check_main
from flightstack.mission.schema import load_mission
from flightstack.mission.spec import (
    CircleSegment,
    FigureEightSegment,
    GotoSegment,
    HoverSegment,
    LandSegment,
    LineSegment,
    TakeoffSegment,
    WaypointsSegment,
)
from flightstack.mission.yamlsafe import MAX_FILE_BYTES

FIX = Path(__file__).resolve().parents[2] / "fixtures" / "missions"
LINE_RE = re.compile(r"^(?P<file>[^\n]+?):(?P<line>\d+): (?P<key>[^:\n]+): (?P<problem>[^\n]+)$")


def _error(path: Path) -> re.Match[str]:
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    text = str(info.value)
    m = LINE_RE.match(text)
    assert m is not None, f"not one FILE:LINE: KEY: problem line: {text!r}"
    assert m["file"] == str(path)
    return m


def _check_exit(path: Path) -> str:
    out, err = io.StringIO(), io.StringIO()
    assert check_main([str(path)], out=out, err=err) == 2
    assert out.getvalue() == ""
    lines = err.getvalue().splitlines()
    assert len(lines) == 1
    return lines[0]


# ----------------------------------------------------------------------------- good files


def test_minimal_mission_defaults() -> None:
    spec = load_mission(FIX / "good_minimal.yaml")
    assert spec.name == "minimal"
    assert (spec.vehicle, spec.sensors) == ("hummingbird", "default")
    assert (spec.controller.position, spec.controller.attitude, spec.controller.params) == (
        "ude",
        "ude",
        "paper",
    )
    assert spec.controller.feedforward == "paper"
    assert spec.estimator.mode == "fused"
    assert spec.seed is None
    assert spec.expect.no_failsafe and spec.expect.failsafe is None
    t, h, land = spec.segments
    assert isinstance(t, TakeoffSegment) and t.z_m == pytest.approx(-0.7)
    assert isinstance(h, HoverSegment) and h.duration_s == 2.0
    assert isinstance(land, LandSegment) and land.descent_speed_m_s == L.DEFAULT_DESCENT_SPEED_M_S
    g = spec.geofence
    assert (g.x_min_m, g.x_max_m, g.max_altitude_m) == (-3.0, 3.0, 2.5)


def test_every_key_is_read_in_si() -> None:
    spec = load_mission(FIX / "good_everything.yaml")
    assert spec.vehicle == "rotorpy" and spec.sensors == "ideal" and spec.seed == 42
    c = spec.controller
    assert (c.position, c.attitude, c.params, c.feedforward) == ("pid", "ude", "paper_case5", "physical")
    assert dict(c.overrides) == {"x.lambda_per_s": 0.8, "roll.t_s": 0.02}
    assert spec.estimator.mode == "paper" and spec.estimator.source == "udpin:0.0.0.0:14560"
    assert spec.geofence.radius_m == 4.0 and spec.geofence.max_altitude_m == 3.0
    seg = spec.segments
    assert isinstance(seg[0], TakeoffSegment) and seg[0].name == "up" and seg[0].z_m == -1.0
    assert isinstance(seg[1], HoverSegment) and seg[1].yaw_rad == pytest.approx(math.pi / 2)
    g = seg[2]
    assert isinstance(g, GotoSegment) and (g.x_m, g.y_m, g.z_m) == (1.0, 0.5, -1.2)
    assert g.yaw_rad == pytest.approx(math.radians(45)) and g.speed_m_s == 0.8 and g.duration_s is None
    g2 = seg[3]
    assert isinstance(g2, GotoSegment) and g2.y_m is None and g2.z_m is None and g2.duration_s == 4.0
    assert g2.speed_m_s is None
    w = seg[4]
    assert isinstance(w, WaypointsSegment) and len(w.points) == 2 and w.points[1].z_m == -0.9
    ln = seg[5]
    assert isinstance(ln, LineSegment) and ln.end.z_m == -1.0 and ln.start.z_m is None
    ci = seg[6]
    assert isinstance(ci, CircleSegment) and ci.direction == "cw" and ci.laps == 1.5
    assert ci.start_angle_rad == pytest.approx(math.pi / 2) and ci.z_m == -1.0
    f8 = seg[7]
    assert isinstance(f8, FigureEightSegment) and f8.axis_rad == pytest.approx(math.pi / 4)
    la = seg[8]
    assert isinstance(la, LandSegment) and la.touchdown_thrust_frac == 0.7 and la.touchdown_dwell_s == 0.8
    d = {x.name: x for x in spec.disturbances}
    assert d["push"].point == "force_x" and d["push"].magnitude == 1.0 and d["push"].end_s == 6.0
    sin = d["d1_pitch_ref"]
    assert sin.amplitude == pytest.approx(math.radians(2)) and sin.phase_rad == pytest.approx(math.pi / 2)
    assert sin.end_s == math.inf
    assert d["d2_tau_yaw"].magnitude == 0.01
    assert [p.action for p in spec.pilot] == ["take_over", "sticks", "release"]
    assert spec.pilot[1].pitch_norm == -0.2 and spec.pilot[1].throttle_norm == 0.55
    assert spec.pilot[0].throttle_norm == 0.5 and spec.pilot[1].roll_norm == 0.0
    assert [(f.name, f.start_s, f.end_s) for f in spec.faults] == [
        ("sonar_loss", 40, 41),
        ("link_loss", 45, 45.5),
    ]
    s = spec.sim
    assert s.wind_ned_m_s == (0.5, -0.2, 0.0) and s.gust_sigma_m_s == 0.2 and s.battery_sag is True
    assert s.mismatch is not None and s.mismatch.inertia_frac == -0.1
    assert s.payload_change is not None and (s.payload_change.t_s, s.payload_change.mass_kg) == (20.0, 0.05)
    e = spec.expect
    assert e.failsafe == "link_lost" and not e.no_failsafe
    top, windowed = e.limits
    assert top.window_s == (5.0, 25.0) and windowed.window_s == (30.0, 40.0)
    assert top.rmse_att is not None and top.rmse_att.yaw_rad == pytest.approx(math.radians(2.0))
    assert top.max_error_true_m is not None and top.max_error_true_m.y == 0.4
    assert [x.name for x in e.disturbances] == ["push", None]
    assert [(x.event, x.detail, x.window_s) for x in e.events] == [
        ("mode", "manual", (30.0, 31.0)),
        ("fault_on", None, None),
    ]
    # lines are kept for errors found later
    assert (
        spec.where("controller.overrides.x.lambda_per_s") == f"{FIX / 'good_everything.yaml'}:12: "
        "controller.overrides.x.lambda_per_s"
    )
    assert spec.segments[6].line == 30


# ----------------------------------------------------------------------------- bad files (fixtures)

BAD = [
    # fixture, line, key, problem (regex)
    ("bad_syntax.yaml", 6, "yaml", r"syntax error: expected ',' or '\}'.*flow mapping that starts on line 4"),
    ("bad_unknown_key.yaml", 5, "segments[1].circle.diamter_m", r"unknown key; did you mean 'diameter_m'\?"),
    ("bad_wrong_type.yaml", 5, "segments[1].hover.duration_s", r"expected a number, got a string \('five'\)"),
    ("bad_nan.yaml", 4, "segments[0].takeoff.altitude_m", r"must be a finite number, got \.nan"),
    ("bad_negative_duration.yaml", 6, "segments[2].hover.duration_s", r"must be > 0 s \(got -5\)"),
    ("bad_out_of_fence.yaml", 9, "segments[1].goto.x_m", r"\(5, 0\) m is outside the geofence"),
    (
        "bad_altitude_out_of_fence.yaml",
        6,
        "segments[1].goto.altitude_m",
        r"altitude 3.5 m is above 1.8 m.*geofence",
    ),
    ("bad_empty.yaml", 1, "file", r"empty file"),
    (
        "bad_alias_bomb.yaml",
        None,
        None,
        r"expands to more than 100000 nodes through aliases \(alias bomb\?\)",
    ),
    ("bad_alias_count.yaml", 106, "yaml", r"more than 100 alias uses"),
    ("bad_object_tag.yaml", 2, "description", r"object tag '!!python/object/apply:os.system' is not allowed"),
]


@pytest.mark.parametrize(("name", "line", "key", "problem"), BAD, ids=[b[0] for b in BAD])
def test_bad_fixture_is_one_line_error(name: str, line: int | None, key: str | None, problem: str) -> None:
    path = FIX / name
    m = _error(path)
    if line is not None:
        assert int(m["line"]) == line
    if key is not None:
        assert m["key"] == key
    assert re.search(problem, m["problem"]), m["problem"]
    assert _check_exit(path) == m.group(0)


def test_huge_file_is_refused_before_parsing(tmp_path: Path) -> None:
    # given: a file one byte over the limit, which would not even be valid YAML
    path = tmp_path / "huge.yaml"
    path.write_bytes(b"name: huge\n" + b"[" * (MAX_FILE_BYTES - 10))
    # then: refused on its size, not on its syntax
    m = _error(path)
    assert (m["line"], m["key"]) == ("1", "file")
    assert "larger than 1048576 bytes" in m["problem"]
    assert _check_exit(path) == m.group(0)


def test_object_tag_is_never_constructed(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    path = tmp_path / "tag.yaml"
    path.write_text(f"name: !!python/object/apply:os.system ['touch {marker}']\nsegments: []\n")
    _error(path)
    assert not marker.exists()


def test_check_main_mixes_ok_and_errors() -> None:
    out, err = io.StringIO(), io.StringIO()
    code = check_main([str(FIX / "good_minimal.yaml"), str(FIX / "bad_nan.yaml")], out=out, err=err)
    assert code == 2
    assert out.getvalue() == f"OK {FIX / 'good_minimal.yaml'}\n"
    assert err.getvalue().startswith(f"{FIX / 'bad_nan.yaml'}:4: ")
    assert check_main([], out=out, err=err) == 2


def test_missing_file(tmp_path: Path) -> None:
    m = _error(tmp_path / "nope.yaml")
    assert m["key"] == "file" and "cannot read" in m["problem"]


# ----------------------------------------------------------------------------- more bad inputs (inline)

HEAD = "name: t\nsegments:\n  - takeoff: {altitude_m: 0.7}\n"
TAIL = "  - land\n"

INLINE = [
    # (description, text, line, key, problem regex)
    ("duplicate key", "name: a\nname: b\n", 2, "name", r"duplicate key \(first given on line 1\)"),
    ("recursive alias", "a: &a [*a]\n", 1, "a[0]", r"recursive alias"),
    (
        "custom tag",
        HEAD + "  - hover: !mine {duration_s: 1}\n" + TAIL,
        4,
        "segments[1].hover",
        r"tag '!mine'",
    ),
    ("timestamp", "name: 2024-01-01\n", 1, "name", r"tag '!!timestamp' is not allowed"),
    ("two documents", "name: a\n---\nname: b\n", 2, "yaml", r"expected a single document"),
    ("not a mapping", "- a\n- b\n", 1, "document", r"expected a mapping of mission keys, got a list"),
    ("missing name", "segments: []\n", 1, "name", r"missing"),
    ("missing segments", "name: x\n", 1, "segments", r"missing"),
    ("unknown top key", "name: x\nsegmnts: []\n", 2, "segmnts", r"did you mean 'segments'"),
    ("inf", HEAD + "  - hover: {duration_s: .inf}\n" + TAIL, 4, "segments[1].hover.duration_s", r"finite"),
    (
        "nan spelled",
        HEAD + "  - hover: {duration_s: nan}\n" + TAIL,
        4,
        "segments[1].hover.duration_s",
        r"finite",
    ),
    (
        "bool for number",
        HEAD + "  - hover: {duration_s: yes}\n" + TAIL,
        4,
        "segments[1].hover.duration_s",
        r"expected a number, got a boolean",
    ),
    (
        "quoted number",
        HEAD + "  - hover: {duration_s: '5'}\n" + TAIL,
        4,
        "segments[1].hover.duration_s",
        r"expected a number, got a string",
    ),
    ("number for string", "name: 5\nsegments: []\n", 1, "name", r"expected a string, got an integer"),
    (
        "two kinds in one item",
        HEAD + "  - {hover: {duration_s: 1}, land: {}}\n" + TAIL,
        4,
        "segments[1]",
        r"exactly one kind",
    ),
    ("unknown kind", HEAD + "  - spiral: {}\n" + TAIL, 4, "segments[1].spiral", r"unknown key"),
    (
        "takeoff not first",
        "name: t\nsegments:\n  - hover: {duration_s: 1}\n  - land\n",
        3,
        "segments[0]",
        r"first segment must be takeoff",
    ),
    (
        "land not last",
        HEAD + "  - land\n  - hover: {duration_s: 1}\n",
        4,
        "segments[1]",
        r"land only as the last",
    ),
    (
        "second takeoff",
        HEAD + "  - takeoff: {altitude_m: 1}\n" + TAIL,
        4,
        "segments[1]",
        r"takeoff only as the first",
    ),
    (
        "altitude and z",
        HEAD.replace("{altitude_m: 0.7}", "{altitude_m: 0.7, z_m: -0.7}") + TAIL,
        3,
        "segments[0].takeoff.altitude_m",
        r"only one of z_m, altitude_m",
    ),
    (
        "below dead zone",
        HEAD.replace("0.7", "0.2") + TAIL,
        3,
        "segments[0].takeoff.altitude_m",
        r"below the 0.4 m.*dead zone",
    ),
    (
        "positive z is underground",
        HEAD.replace("altitude_m: 0.7", "z_m: 0.7") + TAIL,
        3,
        "segments[0].takeoff.z_m",
        r"below the 0.4 m",
    ),
    (
        "too fast",
        HEAD + "  - goto: {x_m: 1, speed_m_s: 30}\n" + TAIL,
        4,
        "segments[1].goto.speed_m_s",
        r"must be <= 3 m/s \(got 30\)",
    ),
    (
        "too hard",
        HEAD + "  - goto: {x_m: 1, accel_m_s2: 9}\n" + TAIL,
        4,
        "segments[1].goto.accel_m_s2",
        r"must be <= 5 m/s\^2",
    ),
    (
        "climb too fast",
        HEAD.replace("{altitude_m: 0.7}", "{altitude_m: 0.7, climb_speed_m_s: 2}") + TAIL,
        3,
        "segments[0].takeoff.climb_speed_m_s",
        r"must be <= 1 m/s",
    ),
    (
        "goto too quick",
        HEAD + "  - goto: {x_m: 2, duration_s: 0.5}\n" + TAIL,
        4,
        "segments[1].goto.duration_s",
        r"goto: acceleration 16.96 m/s\^2 at t = 2.36 s is above the 5 m/s\^2 limit",
    ),
    (
        "circle too fast",
        HEAD + "  - circle: {diameter_m: 2, period_s: 1.5}\n" + TAIL,
        4,
        "segments[1].circle.period_s",
        r"needs 4.19 m/s, above the 3 m/s limit",
    ),
    (
        "circle too tight",
        HEAD + "  - circle: {diameter_m: 0.2, period_s: 0.8}\n" + TAIL,
        4,
        "segments[1].circle.period_s",
        r"m/s\^2 .* deg tilt.*make period_s longer",
    ),
    (
        "circle outside fence",
        HEAD + "  - circle: {centre: {x_m: 2}, diameter_m: 2, period_s: 20}\n" + TAIL,
        4,
        "segments[1].circle.diameter_m",
        r"leaves the geofence",
    ),
    (
        "eight outside fence",
        HEAD + "  - figure_eight: {length_m: 6, period_s: 30}\n" + TAIL,
        4,
        "segments[1].figure_eight.length_m",
        r"outside the geofence",
    ),
    (
        "bad direction",
        HEAD + "  - circle: {diameter_m: 1, period_s: 10, direction: clockwise}\n" + TAIL,
        4,
        "segments[1].circle.direction",
        r"not one of cw, ccw",
    ),
    ("goto nothing", HEAD + "  - goto: {speed_m_s: 1}\n" + TAIL, 4, "segments[1].goto", r"at least one of"),
    (
        "goto speed and duration",
        HEAD + "  - goto: {x_m: 1, speed_m_s: 1, duration_s: 3}\n" + TAIL,
        4,
        "segments[1].goto.duration_s",
        r"only one of speed_m_s, duration_s",
    ),
    (
        "empty waypoints",
        HEAD + "  - waypoints: {points: []}\n" + TAIL,
        4,
        "segments[1].waypoints.points",
        r"at least 1 item",
    ),
    ("hover needs options? no: bare goto", HEAD + "  - goto\n" + TAIL, 4, "segments[1]", r"needs options"),
    (
        "fence without takeoff point",
        "name: t\ngeofence: {x_m: [1, 3]}\nsegments: []\n",
        2,
        "geofence.x_m",
        r"must contain the take-off point",
    ),
    (
        "fence radius and box",
        "name: t\ngeofence: {radius_m: 3, x_m: [-1, 1]}\nsegments: []\n",
        2,
        "geofence.x_m",
        r"only one of radius_m, x_m",
    ),
    (
        "fence too low",
        "name: t\ngeofence: {max_altitude_m: 0.5}\nsegments: []\n",
        2,
        "geofence.max_altitude_m",
        r"must be >= 0.6 m",
    ),
    ("vehicle", HEAD + TAIL + "vehicle: crazyflie\n", 5, "vehicle", r"not one of hummingbird"),
    (
        "controller",
        HEAD + TAIL + "controller: {position: lqr}\n",
        5,
        "controller.position",
        r"not one of ude, pid",
    ),
    (
        "param set",
        HEAD + TAIL + "controller: {params: papr}\n",
        5,
        "controller.params",
        r"did you mean 'paper'",
    ),
    (
        "override key",
        HEAD + TAIL + "controller: {overrides: {lambda: 1}}\n",
        5,
        "controller.overrides.lambda",
        r"<axis>.<parameter_with_unit>",
    ),
    ("estimator", HEAD + TAIL + "estimator: {mode: ekf}\n", 5, "estimator.mode", r"not one of paper, fused"),
    ("seed", "name: t\nseed: -1\n" + HEAD[8:] + TAIL, 2, "seed", r"must be >= 0"),
    (
        "disturbance unit",
        HEAD + TAIL + "disturbances:\n  - {point: tau_roll, kind: step, start_s: 1, magnitude_deg: 5}\n",
        6,
        "disturbances[0].magnitude_deg",
        r"point tau_roll takes magnitude_nm \(N m\)",
    ),
    (
        "disturbance too big",
        HEAD + TAIL + "disturbances:\n  - {point: pitch_ref, kind: step, start_s: 1, magnitude_deg: 45}\n",
        6,
        "disturbances[0].magnitude_deg",
        r"must be <= 30 deg",
    ),
    (
        "disturbance end before start",
        HEAD + TAIL + "disturbances:\n  - {point: roll_ref, kind: step, start_s: 2, "
        "end_s: 1, magnitude_deg: 5}\n",
        6,
        "disturbances[0].end_s",
        r"must be after start_s",
    ),
    (
        "disturbance after the flight",
        HEAD + TAIL + "disturbances:\n  - {point: roll_ref, kind: step, start_s: 100, magnitude_deg: 5}\n",
        6,
        "disturbances[0].start_s",
        r"after the mission's nominal end",
    ),
    (
        "sinusoid without frequency",
        HEAD + TAIL + "disturbances:\n  - {point: roll_ref, kind: sinusoid, start_s: 1, amplitude_deg: 5}\n",
        6,
        "disturbances[0].frequency_hz",
        r"missing",
    ),
    (
        "step with amplitude",
        HEAD + TAIL + "disturbances:\n  - {point: roll_ref, kind: step, start_s: 1, amplitude_deg: 5}\n",
        6,
        "disturbances[0].amplitude_deg",
        r"a step has no amplitude_deg",
    ),
    (
        "unknown point",
        HEAD + TAIL + "disturbances:\n  - {point: thrust, kind: step, start_s: 1}\n",
        6,
        "disturbances[0].point",
        r"not one of roll_ref",
    ),
    (
        "pilot never releases",
        HEAD + TAIL + "pilot:\n  - {t_s: 1, action: take_over}\n",
        6,
        "pilot",
        r"never releases",
    ),
    (
        "pilot sticks before take over",
        HEAD + TAIL + "pilot:\n  - {t_s: 1, action: sticks, roll_norm: 0.1}\n",
        6,
        "pilot[0].action",
        r"before the pilot takes over",
    ),
    (
        "pilot out of order",
        HEAD + TAIL + "pilot:\n  - {t_s: 2, action: take_over}\n  - {t_s: 1, action: release}\n",
        7,
        "pilot[1].t_s",
        r"time order",
    ),
    (
        "stick range",
        HEAD + TAIL + "pilot:\n  - {t_s: 1, action: take_over}\n  - {t_s: 1, action: sticks, "
        "throttle_norm: 1.5}\n  - {t_s: 2, action: release}\n",
        7,
        "pilot[1].throttle_norm",
        r"must be <= 1",
    ),
    (
        "fault name",
        HEAD + TAIL + "faults:\n  - {name: gps_loss, start_s: 1}\n",
        6,
        "faults[0].name",
        r"not one of flow_loss",
    ),
    (
        "faults overlap",
        HEAD + TAIL + "faults:\n  - {name: flow_loss, start_s: 1, end_s: 3}\n"
        "  - {name: flow_loss, start_s: 2, end_s: 4}\n",
        7,
        "faults[1].start_s",
        r"overlaps",
    ),
    (
        "window after the end",
        HEAD + TAIL + "expect:\n  window_s: [1, 500]\n  rmse_m: {x: 0.1}\n",
        6,
        "expect.window_s",
        r"after the mission's nominal end",
    ),
    (
        "window reversed",
        HEAD + TAIL + "expect:\n  window_s: [3, 1]\n  rmse_m: {x: 0.1}\n",
        6,
        "expect.window_s",
        r"after its start",
    ),
    (
        "window alone",
        HEAD + TAIL + "expect:\n  window_s: [1, 2]\n",
        6,
        "expect.window_s",
        r"without any limit",
    ),
    (
        "negative limit",
        HEAD + TAIL + "expect:\n  rmse_m: {x: -0.1}\n",
        6,
        "expect.rmse_m.x",
        r"must be > 0 m",
    ),
    ("limit axis", HEAD + TAIL + "expect:\n  rmse_m: {roll: 0.1}\n", 6, "expect.rmse_m.roll", r"unknown key"),
    (
        "failsafe contradiction",
        HEAD + TAIL + "expect:\n  no_failsafe: true\n  failsafe: geofence_breach\n",
        6,
        "expect.no_failsafe",
        r"contradicts",
    ),
    (
        "unknown disturbance",
        HEAD + TAIL + "disturbances:\n  - {name: x, point: roll_ref, kind: step, start_s: 1, "
        "magnitude_deg: 1}\nexpect:\n  disturbances:\n    - {name: y, max_peak_m: 1}\n",
        9,
        "expect.disturbances[0].name",
        r"no disturbance named 'y'",
    ),
    (
        "sim mismatch",
        HEAD + TAIL + "sim:\n  mismatch: {mass_frac: 0.9}\n",
        6,
        "sim.mismatch.mass_frac",
        r"must be <= 0.5",
    ),
    (
        "wind vector",
        HEAD + TAIL + "sim:\n  wind_ned_m_s: [1, 2]\n",
        6,
        "sim.wind_ned_m_s",
        r"at least 3 items",
    ),
]


@pytest.mark.parametrize(("desc", "text", "line", "key", "problem"), INLINE, ids=[c[0] for c in INLINE])
def test_bad_input_is_one_line_error(
    tmp_path: Path, desc: str, text: str, line: int, key: str, problem: str
) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(text)
    m = _error(path)
    assert (int(m["line"]), m["key"]) == (line, key), m.group(0)
    assert re.search(problem, m["problem"]), m.group(0)


def test_one_coordinate_goto_is_checked_on_the_flown_path(tmp_path: Path) -> None:
    # given: a radius fence; goto x alone is inside at y = 0 but the vehicle is at y = 2.5
    path = tmp_path / "m.yaml"
    path.write_text(
        HEAD.replace("name: t\n", "name: t\ngeofence: {radius_m: 3}\n")
        + "  - goto: {y_m: 2.5}\n  - goto: {x_m: 2.0}\n"
        + TAIL
    )
    m = _error(path)
    assert m["key"] == "segments[2].goto.speed_m_s" or m["key"] == "segments[2].goto"
    assert "outside the geofence" in m["problem"]
