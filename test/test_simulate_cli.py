"""scripts/simulate.py end to end (subprocesses), and the settings it reads (octo_ros.spec.settings, config/*.yaml)."""

import csv
import json
import math
import os
import signal
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from octo_ros.plots import SNAPSHOT_SIZE_PX, XYZ_SIZE_PX
from octo_ros.spec import settings

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "simulate.py"


def _simulate(*args, cwd=None, timeout=300):
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)


def _png_size(path):
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def _strict_json(path):
    def no_constant(name):
        raise AssertionError(f"{path} holds {name}")

    return json.loads(Path(path).read_text(), parse_constant=no_constant)


# --------------------------------------------------------------------------- successful runs

def test_tracking_run_writes_its_outputs(tmp_path):
    out = tmp_path / "line-run"
    p = _simulate("--trajectory", "line", "--controller", "tracking", "--segments", 10, "--dt", 0.002,
                  "--output", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    # the summary table, metrics in mm and % of L0 beside the paper's claim
    assert "converged" in p.stdout and "NOT converged" not in p.stdout
    assert "rmse in time" in p.stdout and "% of L0" in p.stdout and "< 0.3 % L0 = 15.0 mm: within" in p.stdout
    # progress on stderr, a line every 0.5 s of simulated time when not on a terminal
    progress = [ln for ln in p.stderr.splitlines() if ln.startswith("t =")]
    assert len(progress) >= 10 and "tracking" in progress[-1]

    s = _strict_json(out / "summary.json")
    for key in ("trajectory", "segments", "preset", "controller", "resolution", "converged", "rmse_curve_m",
                "rmse_time_m", "max_error_m", "paper_metric_m", "waypoints_reached", "steps", "sim_time_s",
                "wall_time_s", "cycles_per_s", "volume_drift_max", "fold_crossings", "stop_reason", "parameters"):
        assert key in s, key
    assert (s["trajectory"], s["segments"], s["preset"], s["controller"], s["resolution"]) == (
        "line", 10, "paper", "tracking", "twist")
    assert s["converged"] is True and s["stop_reason"] == ""
    assert s["dt_s"] == pytest.approx(0.002) and s["duration_s"] == 5.0 and s["gain"] == 20.0
    assert s["rmse_time_m"] <= 1e-4 and s["max_error_m"] <= 1e-3
    assert s["rmse_time_pct_L0"] == pytest.approx(100 * s["rmse_time_m"] / 5.0)
    assert s["volume_drift_max"] <= 1e-9
    assert s["waypoints_reached"] is None
    assert s["parameters"]["arm.segments"] == 10 and s["parameters"]["dt"] == 0.002
    assert 5.0 < s["sim_time_s"] < 7.0

    with open(out / "tip.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "x", "y", "z", "x_d", "y_d", "z_d"]
    data = [[float(v) for v in r] for r in rows[1:]]
    assert len(data) == s["steps"] + 1
    assert data[0] == [0.0, 0.0, 0.0, 5.0, -0.5, 0.5, 6.0]  # home tip; the line's start p_d(0)
    t = [r[0] for r in data]
    assert all(b > a for a, b in zip(t, t[1:])) and t[-1] == pytest.approx(s["sim_time_s"])
    last = data[-1]
    assert math.dist(last[1:4], (2.5, 3.5, 7.0)) < 1e-3 and math.dist(last[4:7], (2.5, 3.5, 7.0)) < 1e-9

    assert _png_size(out / "snapshots.png") == SNAPSHOT_SIZE_PX
    assert _png_size(out / "tip_xyz.png") == XYZ_SIZE_PX
    assert (out / "snapshots.png").stat().st_size > 20_000 and (out / "tip_xyz.png").stat().st_size > 20_000


def test_switching_run_on_a_csv_file_with_default_output_dir(tmp_path):
    traj = tmp_path / "nudge.csv"
    traj.write_text("# t,x,y,z\n0, 0.0, 0.0, 5.0\n1, 0.3, 0.1, 5.1\n2, 0.5, 0.3, 5.0\n")
    p = _simulate("--trajectory", traj, "--segments", 8, "--dt", 0.002, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = tmp_path / "runs" / "nudge-switching"
    s = _strict_json(out / "summary.json")
    assert s["trajectory"] == "nudge" and s["trajectory_source"] == str(traj)
    assert s["controller"] == "switching" and s["waypoints_reached"] == 21 and s["converged"] is True
    assert s["rmse_curve_m"] < 0.01
    assert [d["index"] for d in s["dwell"]] == list(range(21))
    assert "21/21 waypoints" in p.stdout


def test_leg_pinv_from_paper_exits_1_with_one_clear_line(tmp_path):
    p = _simulate("--trajectory", "ellipse", "--resolution", "leg_pinv", "--preset", "paper", "--quiet",
                  "--output", tmp_path / "pinv")
    assert p.returncode == 1
    assert p.stdout == ""
    lines = p.stderr.splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("simulate: not converged: step ")
    assert "unreachable" in lines[0] and "segment " in lines[0] and "twist" in lines[0]
    assert "Traceback" not in p.stderr and "nan" not in lines[0].lower()
    s = _strict_json(tmp_path / "pinv" / "summary.json")
    assert s["converged"] is False and s["resolution"] == "leg_pinv" and s["stop_segment"] >= 1
    assert s["steps"] <= 5


def test_without_quiet_the_failed_run_prints_its_table(tmp_path):
    p = _simulate("--trajectory", "reach", "--resolution", "leg_pinv", "--no-output")
    assert p.returncode == 1 and "Traceback" not in p.stderr
    assert "NOT converged" in p.stdout and "stopped: step" in p.stdout
    assert "nan" not in p.stdout.lower()
    assert p.stderr.splitlines()[-1].startswith("simulate: not converged:")


def test_interrupt_exits_130_without_traceback(tmp_path):
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "--trajectory", "fetch", "--controller", "tracking",
                             "--duration", "600", "--time-limit", "700", "--no-output"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        first = proc.stderr.readline()  # the first progress line: the loop is running
        assert first.startswith("t =")
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert "Traceback" not in err and err.splitlines()[-1] == "simulate: interrupted"


# --------------------------------------------------------------------------- bad input

_CSV = {
    "empty.csv": "",
    "noheader.csv": "0,0,0,5\n1,1,1,5\n",
    "nocolumn.csv": "t,x,y\n0,0,0\n1,1,1\n",
    "text.csv": "t,x,y,z\n0,0,0,5\n1,abc,0,5\n",
    "nan.csv": "t,x,y,z\n0,0,0,5\n1,nan,0,5\n",
    "descending.csv": "t,x,y,z\n0,0,0,5\n1,0,0,5.1\n1,0.1,0,5.1\n",
    "onepoint.csv": "t,x,y,z\n0,0,0,5\n",
    "far.csv": "t,x,y,z\n0,0,0,5\n1,0,0,12\n2,0,0,40\n",
}
_YAML = {
    "bad_gain.yaml": "/**:\n  ros__parameters:\n    controller:\n      gain: -1.0\n",
    "typo.yaml": "/**:\n  ros__parameters:\n    controller:\n      gian: 3.0\n",
    "bad_type.yaml": "/**:\n  ros__parameters:\n    arm:\n      segments: many\n",
    "crossed.yaml": "/**:\n  ros__parameters:\n    limits:\n      l_min: 0.9\n      l_max: 0.5\n",
    # the package's arm and shortest leg before issue 13 (alpha = 0.95 at every N, as config/examples/ has it)
    "absolute_l_min.yaml": "/**:\n  ros__parameters:\n    arm:\n      alpha: 0.95\n    limits:\n      l_min: 0.08\n",
    "syntax.yaml": "/**:\n  ros__parameters:\n    controller: [gain\n",
}

BAD = [
    # (arguments, substrings the one stderr line must hold)
    (["--trajectory", "spiral"], ["argument --trajectory", "unknown trajectory 'spiral'", "ellipse"]),
    (["--segments", "0"], ["argument --segments", "0 is out of range [1, 2000]"]),
    (["--segments", "2.5"], ["argument --segments", "invalid int value"]),
    (["--dt", "0"], ["argument --dt", "out of range"]),
    (["--dt", "-0.001"], ["argument --dt", "out of range"]),
    (["--dt", "nan"], ["argument --dt", "not a number"]),
    (["--gain", "0"], ["argument --gain", "out of range"]),
    (["--gain", "-20"], ["argument --gain", "out of range"]),
    (["--duration", "0"], ["argument --duration", "out of range"]),
    (["--duration", "-5"], ["argument --duration", "out of range"]),
    (["--gamma", "0"], ["argument --gamma", "out of range"]),
    (["--gamma", "-0.05"], ["argument --gamma", "out of range"]),
    (["--waypoints", "1"], ["argument --waypoints", "out of range [2,"]),
    (["--time-limit", "0"], ["argument --time-limit"]),
    (["--controller", "pid"], ["argument --controller", "invalid choice", "switching"]),
    (["--preset", "huge"], ["argument --preset", "invalid choice", "equal_length"]),
    (["--gain", "600", "--dt", "0.002"], ["gain * dt", "1.2", "must be < 1", "--gain", "--dt"]),
    (["--trajectory", "{tmp}/missing.csv"], ["argument --trajectory", "missing.csv", "not found"]),
    (["--trajectory", "{tmp}/empty.csv"], ["argument --trajectory", "empty.csv", "empty"]),
    (["--trajectory", "{tmp}/noheader.csv"], ["noheader.csv:1", "no header", "t,x,y,z"]),
    (["--trajectory", "{tmp}/nocolumn.csv"], ["nocolumn.csv:1", "lacks column(s) z"]),
    (["--trajectory", "{tmp}/text.csv"], ["text.csv:3", "column 'x'", "abc", "finite"]),
    (["--trajectory", "{tmp}/nan.csv"], ["nan.csv:3", "column 'x'", "finite"]),
    (["--trajectory", "{tmp}/descending.csv"], ["descending.csv:4", "strictly ascending"]),
    (["--trajectory", "{tmp}/onepoint.csv"], ["onepoint.csv", "only 1 data row", "at least 2"]),
    (["--trajectory", "{tmp}/far.csv"], ["argument --trajectory", "waypoint ", "(0, 0,", "from the base",
                                         "beyond the arm's reach", "limits.l_max"]),
    # the default limits scale with the arm (N = 50 runs); an absolute l_min that excludes the home is refused
    (["--segments", "50", "--config", "{tmp}/absolute_l_min.yaml"],
     ["limits.l_min = 0.08 m excludes the home pose", "segments 26..28", "N = 50", "0.07925 m", "lower limits.l_min",
      "arm.segments from --segments"]),
    (["--config", "{tmp}/missing.yaml"], ["argument --config", "missing.yaml", "not found"]),
    (["--config", "{tmp}/bad_gain.yaml"], ["bad_gain.yaml", "controller.gain", "-1.0", "out of range [0.001,"]),
    (["--config", "{tmp}/typo.yaml"], ["typo.yaml", "unknown parameter controller.gian", "gain"]),
    (["--config", "{tmp}/bad_type.yaml"], ["bad_type.yaml", "arm.segments", "'many'", "int"]),
    (["--config", "{tmp}/crossed.yaml"], ["l_min < l_max", "crossed.yaml"]),
    (["--config", "{tmp}/syntax.yaml"], ["syntax.yaml", "invalid YAML", "line"]),
]


@pytest.fixture(scope="module")
def bad_inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    for name, text in {**_CSV, **_YAML}.items():
        (d / name).write_text(text)
    return d


@pytest.mark.parametrize("args,expected", BAD, ids=[" ".join(a).replace("{tmp}/", "") for a, _ in BAD])
def test_bad_input_exits_2_with_one_line(bad_inputs, args, expected):
    p = _simulate(*[a.replace("{tmp}", str(bad_inputs)) for a in args], "--no-output", "--quiet")
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert "Traceback" not in p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("simulate: error: ")
    for text in expected:
        assert text in lines[0], (text, lines[0])
    assert p.stdout == ""


def test_main_is_an_entry_point(capsys):
    from octo_ros.cli.simulate import main

    assert main(["--trajectory", "spiral", "--no-output"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("simulate: error: argument --trajectory") and err.count("\n") == 1
    assert main(["--help"]) == 0
    assert "--trajectory NAME|FILE.csv" in capsys.readouterr().out


def test_run_main_statuses(capsys):
    from octo_ros.cli.common import UserError, run_main

    assert run_main(lambda: 0, prog="x") == 0 and run_main(lambda: None, prog="x") == 0
    assert run_main(lambda: 1, prog="x") == 1

    def bad():
        raise UserError("argument --gain: -1 is out of range\n(second line)")

    def interrupted():
        raise KeyboardInterrupt

    assert run_main(bad, prog="x") == 2
    assert capsys.readouterr().err == "x: error: argument --gain: -1 is out of range (second line)\n"
    assert run_main(interrupted, prog="x") == 130
    assert "Traceback" not in capsys.readouterr().err

    def bug():
        raise RuntimeError("internal")

    with pytest.raises(RuntimeError):
        run_main(bug, prog="x")


def test_progress_printer_lines_and_tty(tmp_path):
    import io

    from octo_ros.cli.common import progress_printer

    buf = io.StringIO()
    pr = progress_printer(buf)
    for k in range(21):
        pr(0.25 * k, f"tracking |e| = {k} mm")
    pr.done()
    lines = buf.getvalue().splitlines()
    assert [ln.split()[2] for ln in lines] == [f"{0.5 * k:.3f}" for k in range(11)]

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    pr = progress_printer(tty)
    pr(0.0, "a long first status line")
    pr(0.25, "short")
    pr.done()
    text = tty.getvalue()
    assert text.count("\r") == 2 and text.endswith("\n") and text.count("\n") == 1


# --------------------------------------------------------------------------- settings and config files

@pytest.mark.parametrize("file,group", [("arm.yaml", "arm."), ("controller.yaml", "controller."),
                                        ("limits.yaml", "limits.")])
def test_config_files_hold_the_spec_defaults(file, group):
    path = REPO / "config" / file
    specs = settings.specs_for([group])
    given = settings.load_config([path])
    assert {s.name: given[s.name] for s in specs} == {s.name: s.default for s in specs}
    # every spec is in the file, and every value line carries a comment (unit and range)
    doc = yaml.safe_load(path.read_text())
    flat = doc["/**"]["ros__parameters"][group[:-1]]
    assert set(flat) == {s.name[len(group):] for s in specs}
    if file != "arm.yaml":
        for line in path.read_text().splitlines():
            key = line.split("#")[0].strip()
            if key.endswith(":") or not key or ":" not in key:
                continue
            assert "#" in line and ("," in line.split("#", 1)[1] or "|" in line.split("#", 1)[1]), line


def test_paper_values_are_the_defaults():
    v = settings.defaults()
    assert (v["arm.segments"], v["controller.gain"], v["controller.gamma"], v["controller.waypoints"],
            v["controller.duration"], v["dt"]) == (20, 20.0, 0.05, 21, 5.0, 1e-3)
    assert settings.default_config_paths() == [REPO / "config" / f for f in settings.CONFIG_FILES]
    arm = settings.arm_from(v)
    limits = settings.leg_limits_from(v)
    cfg = settings.controller_config_from(v, limits)
    assert (arm.N, arm.preset, arm.alpha) == (20, "paper", 0.95)
    assert cfg.limits == limits and cfg.mode == "switching" and cfg.resolution == "twist"
    # every spec documents a unit or its choices, and names stay under the three groups (and the loop's dt, realtime)
    for spec in settings.ALL_SPECS:
        assert spec.name in ("dt", "realtime") or spec.name.split(".")[0] in ("arm", "controller", "limits")
        assert spec.description.endswith(".")
        assert spec.choices or spec.kind == "bool" or spec.min is not None


def test_load_config_override_order_and_messages(tmp_path):
    a = tmp_path / "a.yaml"
    b = tmp_path / "b.yaml"
    a.write_text("/**:\n  ros__parameters:\n    controller: {gain: 10, gamma: 0.1}\n    other: {x: 1}\n")
    b.write_text("/octo/controller:\n  ros__parameters:\n    controller: {gain: 15.0}\n"
                 "/octo/simulator:\n  ros__parameters:\n    controller: {gain: 99.0}\n")
    sources = {}
    v = settings.load_config([a, b], sources=sources)
    assert v["controller.gain"] == 15.0 and isinstance(v["controller.gamma"], float) and v["controller.gamma"] == 0.1
    assert sources == {"controller.gain": str(b), "controller.gamma": str(a)}
    assert settings.load_config([a], node_name="/octo/simulator")["controller.gain"] == 10.0
    c = tmp_path / "c.yaml"
    c.write_text("/**:\n  ros__parameters:\n    limits: {v_max: 0.0}\n")
    with pytest.raises(ValueError) as exc:
        settings.load_config([c])
    msg = str(exc.value)
    assert "\n" not in msg and str(c) in msg and "limits.v_max" in msg and "[1e-06, 1e+06]" in msg
