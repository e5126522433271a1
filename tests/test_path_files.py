"""The new path kinds in scenario files: parsing, CSV waypoints, placement, offsets and lambda = 'lap', their
one-line errors ('FILE: robots.r1.path.FIELD: ...'), and the warnings of `pathsync check`."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from agent.paths import Circle, Line, SineCurvature
from agent.splines import Waypoints
from sim.scenario import load_scenario, load_scenario_dict
from sim.scenario.checks import scenario_warnings
from topology.fields import InputError

REPO = Path(__file__).resolve().parents[1]
ROUTE = [[0.0, 0.0], [15.0, -1.0], [30.0, 0.0], [42.0, 6.0], [45.0, 18.0], [36.0, 28.0], [22.0, 26.0], [12.0, 32.0],
         [0.0, 30.0], [-9.0, 20.0], [-7.0, 9.0]]
GAINS = {"k0": 1.0, "epsilon": 2.0, "k1": 3.0, "k2": 3.0, "k3": 3.0, "k4": 2.0}


def one(path: dict, **robot) -> dict:
    return {"duration_s": 1.0, "dt_s": 0.01, "topology": {"robots": ["r1"], "edges": []},
            "speed": {"vmin_mps": 0.5, "vmax_mps": 4.0, "va_hat": 2.0, "vb_hat": 1.0}, "gains": dict(GAINS),
            "robots": {"r1": {"path": path, "initial": {"v_mps": 1.0}, **robot}}}


def test_waypoints_inline_and_csv_give_the_same_path(tmp_path):
    lines = ["# a route", "id,x_m,y_m"] + [f"{i},{x},{y}" for i, (x, y) in enumerate(ROUTE)]
    (tmp_path / "route.csv").write_text("\n".join(lines) + "\n")
    data = one({"kind": "waypoints", "file": "route.csv"})
    import tomli_w
    (tmp_path / "s.toml").write_bytes(tomli_w.dumps(data).encode())
    a = load_scenario(tmp_path / "s.toml").robots[0].path
    b = load_scenario_dict(one({"kind": "waypoints", "points": ROUTE})).robots[0].path
    assert isinstance(a, Waypoints) and a == b
    np.testing.assert_array_equal(a.table.px, b.table.px)
    # a closed route may repeat its first point
    c = load_scenario_dict(one({"kind": "waypoints", "points": ROUTE + [ROUTE[0]]})).robots[0].path
    assert c == b


def test_the_resolved_scenario_reads_back_equal():
    data = {"duration_s": 1.0, "dt_s": 0.01, "topology": {"generate": {"kind": "ring", "n": 4, "prefix": "r"}},
            "speed": {"vmin_mps": 0.5, "vmax_mps": 4.0, "va_hat": 2.0, "vb_hat": 1.0}, "gains": dict(GAINS),
            "helmsman": {"delta": "smooth", "eta_per_m": 0.07},
            "robots": {
                "r1": {"path": {"kind": "waypoints", "points": ROUTE, "offset_m": 2.0, "smoothing_m2": 0.1}},
                "r2": {"path": {"kind": "racetrack", "straight_m": 20.0, "radius_m": 8.0, "transition_m": 4.0,
                                "direction": "cw", "origin": [1.0, 2.0], "rotation_rad": 0.3}},
                "r3": {"path": {"kind": "lemniscate", "half_width_m": 12.0, "offset_m": -0.5}},
                "r4": {"path": {"kind": "circle", "center": [0.0, 0.0], "radius_m": 5.0, "origin": [3.0, 4.0],
                                "rotation_rad": 1.0}},
            }}
    sc = load_scenario_dict(data)
    again = load_scenario_dict(sc.to_dict())
    assert again == sc
    assert again.gains.eta == 0.07
    assert sc.robots[0].path.offset_m == 2.0 and sc.robots[0].path.table.offset == 2.0


def test_placement_of_the_analytic_kinds():
    rot, o = 0.5, [2.0, -1.0]
    c, s = math.cos(rot), math.sin(rot)
    circ = load_scenario_dict(one({"kind": "circle", "center": [1.0, 1.0], "radius_m": 3.0, "start_angle_rad": 0.2,
                                   "origin": o, "rotation_rad": rot})).robots[0].path
    assert circ == Circle(2.0 + c - s, -1.0 + s + c, 3.0, 1, 0.2 + rot)
    line = load_scenario_dict(one({"kind": "line", "point": [1.0, 0.0], "heading_rad": 0.1, "origin": o,
                                   "rotation_rad": rot})).robots[0].path
    assert line == Line(2.0 + c, -1.0 + s, 0.1 + rot)
    sine = load_scenario_dict(one({"kind": "sine_curvature", "start": [0.0, 2.0], "c0_per_m": 0.1,
                                   "amplitude_per_m": 0.2, "period_m": 5.0, "rotation_rad": rot})).robots[0].path
    assert isinstance(sine, SineCurvature) and sine.heading == rot
    assert (sine.x0, sine.y0) == pytest.approx((-2.0 * s, 2.0 * c))
    # not placed: the very same object as before (existing scenarios keep their numbers)
    plain = load_scenario_dict(one({"kind": "circle", "center": [1.0, 1.0], "radius_m": 3.0})).robots[0].path
    assert plain == Circle(1.0, 1.0, 3.0, 1, 0.0)


BAD = [
    ({"kind": "waypoints"}, r"robots\.r1\.path: missing points \(give points = \[\[x, y\], \.\.\.\] or file = 'route\.csv'\)"),
    ({"kind": "waypoints", "points": ROUTE[:4]}, r"robots\.r1\.path\.points: need at least 6 waypoints, got 4"),
    ({"kind": "waypoints", "points": ROUTE[:3] + [ROUTE[2]] + ROUTE[3:]}, r"robots\.r1\.path\.points: waypoints 2 and 3 coincide"),
    ({"kind": "waypoints", "points": ROUTE[:5] + [[1.0, "a"]]},
     r"robots\.r1\.path\.points\[5\]: expected an array of 2 numbers \[x, y\], got an array of length 2"),
    ({"kind": "waypoints", "points": ROUTE, "file": "x.csv"},
     r"robots\.r1\.path: give either points = \[\[x, y\], \.\.\.\] or file = 'route\.csv', not both"),
    ({"kind": "waypoints", "file": "no-such.csv"}, r"robots\.r1\.path\.file: no such file 'no-such\.csv'"),
    ({"kind": "waypoints", "points": ROUTE, "offset_m": 9.0},
     r"robots\.r1\.path\.offset_m: the path cannot be built: offset 9 m is beyond the radius of curvature .* m at s = .* m"),
    ({"kind": "waypoints", "points": ROUTE, "smoothing_m2": -1.0}, r"robots\.r1\.path\.smoothing_m2: must not be negative, got -1"),
    ({"kind": "racetrack", "straight_m": 10.0, "radius_m": 2.0, "transition_m": 7.0},
     r"robots\.r1\.path\.transition_m: must be shorter than the half-turn pi \* radius_m = 6\.283, got 7"),
    ({"kind": "racetrack", "straight_m": 10.0, "radius_m": 2.0, "transition_m": 0.0},
     r"robots\.r1\.path\.transition_m: must be positive, got 0"),
    ({"kind": "racetrack", "straight_m": 10.0, "radius_m": 2.0}, r"robots\.r1\.path\.transition_m: missing"),
    ({"kind": "racetrack", "straight_m": 1e300, "radius_m": 2.0, "transition_m": 1.0},
     r"robots\.r1\.path: the path cannot be built: the path is too long for 200000 knots of at most 0\.25 m"),
    ({"kind": "lemniscate", "half_width_m": -1.0}, r"robots\.r1\.path\.half_width_m: must be positive, got -1"),
    ({"kind": "lemniscate", "half_width_m": 5.0, "radius_m": 3.0}, r"robots\.r1\.path\.radius_m: unknown key"),
    ({"kind": "lemniscate", "half_width_m": 5.0, "origin": [1.0]},
     r"robots\.r1\.path\.origin: expected an array of 2 numbers, got an array of length 1"),
]


@pytest.mark.parametrize("path,line", BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_path_is_one_line(path, line):
    with pytest.raises(InputError, match="^<scenario>: " + line) as exc:
        load_scenario_dict(one(path))
    assert len(str(exc.value).splitlines()) == 1, str(exc.value)


@pytest.mark.parametrize("text,line", [
    ("x,y\n1,2\n", r"route\.csv line 1: the header must name the columns x_m and y_m, got 'x,y'"),
    ("x_m,y_m\n" + "\n".join(f"{x},{y}" for x, y in ROUTE[:3]) + "\n1,zz\n",
     r"route\.csv line 5: expected numbers in columns x_m and y_m, got '1,zz'"),
    ("", r"route\.csv: empty \(expected a header x_m,y_m and one point per line\)"),
    ("x_m,y_m\n1,nan\n", r"route\.csv line 2: coordinates must be finite"),
])
def test_bad_csv_is_one_line(tmp_path, text, line):
    (tmp_path / "route.csv").write_text(text)
    import tomli_w
    (tmp_path / "s.toml").write_bytes(tomli_w.dumps(one({"kind": "waypoints", "file": "route.csv"})).encode())
    with pytest.raises(InputError, match=f"^{tmp_path / 's.toml'}: robots\\.r1\\.path\\.file: {line}$"):
        load_scenario(tmp_path / "s.toml")


def test_bad_helmsman_and_lane_speeds():
    """An offset lane's speed follows its curvature, vd = J lambda (va_hat -/+ vb_hat): checked against the band."""
    data = one({"kind": "waypoints", "points": ROUTE, "offset_m": 4.5})
    with pytest.raises(InputError, match=r"^<scenario>: robots\.r1\.path\.offset_m: on this offset lane vd = J lambda "
                                         r"\(va_hat -/\+ vb_hat\) with J = 1 - offset_m \* cc in \[0\.4174, 1\.561\]: "
                                         r"\[0\.4174, 4\.683\] leaves \[vmin_mps, vmax_mps\] = \[0\.5, 4\]$"):
        load_scenario_dict(data)
    data["speed"].update(vmin_mps=0.4, vmax_mps=5.0)
    load_scenario_dict(data)
    data = one({"kind": "lemniscate", "half_width_m": 5.0})
    data["helmsman"] = {"delta": "paper", "eta_per_m": 0.1}
    with pytest.raises(InputError, match=r"^<scenario>: helmsman\.eta_per_m: applies only with delta = \"smooth\"$"):
        load_scenario_dict(data)
    data["helmsman"] = {"delta": "smoth"}
    with pytest.raises(InputError, match=r"^<scenario>: helmsman\.delta: must be one of 'paper', 'smooth', got 'smoth' "
                                         r"\(did you mean 'smooth'\?\)$"):
        load_scenario_dict(data)


# -- pathsync check warnings -------------------------------------------------------------------

def test_warnings_gains_and_initial_speed():
    data = one({"kind": "line", "point": [0.0, 0.0]})
    assert scenario_warnings(load_scenario_dict(data)) == []
    data["gains"]["k1"] = 0.5
    data["robots"]["r1"]["initial"]["v_mps"] = 0.0
    assert scenario_warnings(load_scenario_dict(data)) == [
        "gains: min{k1, k2, k3} = 0.5 is below vmax_mps / Delta_min = 4 / 2 = 2: Proposition 1's condition "
        "min{k1, k2, k3} >= v / Delta may fail (raise the gains, epsilon or k0, or lower vmax_mps)",
        "robots.r1.initial.v_mps: 0 is outside [vmin_mps, vmax_mps] = [0.5, 4]: Proposition 1 assumes v >= vmin > 0",
    ]


def test_warning_uses_the_smallest_lookahead_along_the_path():
    """On a circle Delta = k0/r + eps everywhere: gains that fail for eps alone can pass there."""
    data = one({"kind": "circle", "center": [0.0, 0.0], "radius_m": 1.0})
    data["gains"].update(k0=2.0, k1=1.0, k2=1.0, k3=1.0)  # vmax / Delta = 4 / (2 + 2) = 1
    assert scenario_warnings(load_scenario_dict(data)) == []
    data["robots"]["r1"]["path"]["radius_m"] = 2.0  # Delta = 3: 4/3 > 1
    assert scenario_warnings(load_scenario_dict(data))[0].startswith(
        "gains: min{k1, k2, k3} = 1 is below vmax_mps / Delta_min = 4 / 3 = 1.333")


def test_pathsync_check_prints_warnings_and_exits_0():
    from tests.test_cli import EXE, assert_no_traceback
    res = subprocess.run([str(EXE), "check", "scenarios/line_abreast.toml"], cwd=REPO, capture_output=True, text=True,
                         timeout=120)
    assert_no_traceback(res)
    assert res.returncode == 0
    assert res.stdout.splitlines() == [
        "scenarios/line_abreast.toml: ok: scenario 'line_abreast', 6 robots, 5 edges",
        "scenarios/line_abreast.toml: warning: robots.r5.initial.v_mps: 0 is outside [vmin_mps, vmax_mps] = [0.2, 3]: "
        "Proposition 1 assumes v >= vmin > 0",
    ]


@pytest.mark.parametrize("name", ["paper", "rosette8", "racetrack", "waypoints", "figure8", "offset_convoy"])
def test_shipped_scenarios_have_no_warnings(name):
    assert scenario_warnings(load_scenario(REPO / "scenarios" / f"{name}.toml")) == []


# -- speed in the metrics ----------------------------------------------------------------------

def test_metrics_count_v_outside_the_band_on_rosette8():
    """rosette8's hub robot r1 brakes through 0 (v = -0.11 m/s at t = 0.1 s, -0.122 at its minimum, recorded
    every step here) and is below vmin = 0.5 until about 0.5 s: counted now, where only vd was before."""
    from sim.engine.ideal import simulate
    from sim.results.metrics import scenario_metrics
    sc = load_scenario(REPO / "scenarios" / "rosette8.toml")
    res = simulate(sc, duration_s=5.0, record_every=1)
    m = scenario_metrics(sc, res.timeseries, res.vd_out_of_range)
    assert m["vd_out_of_range_count"] == 0
    assert m["v_min_mps"]["r1"] == pytest.approx(-0.122, abs=0.002)
    assert m["v_out_of_range_samples"] > 0
    assert 0.3 < m["v_out_of_range_last_s"] < 1.0
    assert set(m["v_min_mps"]) == set(sc.robot_ids) and all(v <= 4.0 for v in m["v_max_mps"].values())
