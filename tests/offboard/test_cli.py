import json

from offboard import cli


def test_simulate_command_writes_summary_and_plot(tmp_path, capsys):
    summary, png = tmp_path / "s.json", tmp_path / "fig3.png"
    code = cli.main(["simulate", "missions/paper_fig3.yaml", "--controller", "l1", "--rate", "100",
                     "--summary", str(summary), "--plot", str(png)])
    assert code == 0
    s = json.loads(summary.read_text())
    assert s["controller"] == "l1" and s["rate_hz"] == 100.0 and s["rms_position_error_m"] < 0.05
    assert png.stat().st_size > 10_000
    assert json.loads(capsys.readouterr().out)["mission"] == "paper_fig3"


def test_simulate_bad_input_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ntrajectory: {type: hover, duration_s: -1}\n")
    assert cli.main(["simulate", str(bad)]) == 2
    assert "trajectory.duration_s" in capsys.readouterr().err
    assert cli.main(["simulate", "missions/paper_fig3.yaml", "--scenario", "no_such_plant"]) == 2


def test_plot_command(tmp_path, capsys):
    assert cli.main(["plot", str(tmp_path)]) == 2  # no flight.csv there
    assert "no flight log" in capsys.readouterr().err


def test_plot_command_draws_a_log(tmp_path):
    import csv
    import math

    from offboard.flightlog import CSV_COLUMNS

    with (tmp_path / "flight.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for k in range(200):
            t = k * 0.004
            row = {c: 0.0 for c in CSV_COLUMNS}
            row.update(t=t, phase="mission", mode="OFFBOARD", x=math.sin(t), ref_x=math.sin(t) + 0.01,
                       err_m=0.01, thrust_n=7.0, sigma_z=12.6)
            w.writerow([row[c] for c in CSV_COLUMNS])
    out = tmp_path / "p.png"
    assert cli.main(["plot", str(tmp_path), "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000


def test_plot_command_draws_an_engagement(tmp_path):
    """A serve engagement's log (hold-off, shadow, then engaged rows, with PX4's ATTITUDE_TARGET columns) is
    drawn as an engagement, with the switch at its first engaged row; a fly log is not."""
    import csv
    import math

    from offboard import plotlog
    from offboard.flightlog import CSV_COLUMNS

    with (tmp_path / "flight.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for k in range(300):
            t = 40.0 + k * 0.004
            phase = "holdoff" if k < 50 else "shadow" if k < 150 else "engaged"
            row = {c: "" for c in CSV_COLUMNS}
            row.update({c: 0.0 for c in ("x", "y", "z", "p", "q", "r", "sp_p", "sp_q", "sp_r", "sigma_x",
                                         "sigma_y", "sigma_z", "z_tilde", "px4_sp_p", "px4_sp_q", "px4_sp_r")})
            row.update(t=t, phase=phase, mode="OFFBOARD" if phase == "engaged" else "POSCTL", armed=1,
                       x=0.02 * math.sin(t), thrust_n=9.8, thrust_norm=0.49 + 0.005 * math.sin(3 * t),
                       px4_thrust=0.49, px4_sp_p=0.1 * math.sin(t), sp_p=0.1 * math.sin(t + 0.1))
            if phase == "engaged":
                row.update(t_mission=t - 40.6, ref_x=0.0, ref_y=0.0, ref_z=0.0, err_m=abs(row["x"]))
            w.writerow([row[c] for c in CSV_COLUMNS])
    (tmp_path / "summary.json").write_text(json.dumps({"mission": "hover", "controller": "l1",
                                                       "rms_position_error_m": 0.044}))
    c = plotlog.read_log(tmp_path)
    assert plotlog.is_serve_log(c) and abs(plotlog.switch_time(c) - 40.6) < 1e-9
    out = tmp_path / "engagement.png"
    assert cli.main(["plot", str(tmp_path), "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    c["phase"][:] = "mission"
    assert not plotlog.is_serve_log(c)


def test_fly_wait_position_mode_and_truth_flags():
    ap = cli.build_parser()
    a = ap.parse_args(["fly", "missions/hover.yaml"])
    assert a.wait_s is None and a.position_mode == "predict" and a.truth is False  # wait as long as it takes
    a = ap.parse_args(["fly", "missions/hover.yaml", "--wait-s", "90", "--position-mode", "hold", "--truth"])
    assert a.wait_s == 90.0 and a.position_mode == "hold" and a.truth is True
    assert ap.parse_args(["fly", "missions/hover.yaml", "--wait", "5"]).wait_s == 5.0  # the old spelling
