"""The tiny campaign end to end, determinism across executors, resume after an interruption."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from offboard import cli
from offboard.campaign import load_campaign, load_rows, run_campaign
from offboard.campaign.campaign import CampaignStateError
from offboard.campaign.results import JOURNAL, RESULTS

from .conftest import same_rows

ROOT = Path(__file__).resolve().parents[3]


def test_tiny_end_to_end_through_the_cli(tmp_path, capsys):
    out = tmp_path / "tiny"
    assert cli.main(["campaign", "tiny", "--workers", "1", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "6/6 runs" in err and "report written" in err
    df = pd.read_parquet(out / RESULTS)  # pandas reads the results file directly
    assert len(df) == 6 and set(df["controller"]) == {"l1", "pid"} and df["run_id"].is_unique
    assert (df["outcome"] == "ok").all(), df[["run_id", "outcome", "message"]]
    assert df.loc[df["nominal"], "p_mass_ratio"].isna().all() and df.loc[~df["nominal"], "p_mass_ratio"].notna().all()
    assert not (out / JOURNAL).exists()
    report = (out / "report.md").read_text()
    for png in ("hop_sih_error_vs_mass_ratio.png", "hop_sih_error_vs_wind.png", "hop_sih_error_vs_rate_loop.png",
                "hop_sih_error_distribution.png"):
        assert (out / png).stat().st_size > 5000 and f"({png})" in report
    assert "Criteria (L1 law)" in report and "sim-s per CPU-s" in report
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 6 and summary["criteria"][0]["mission"] == "hop_sih"
    # the report regenerates from the results alone
    (out / "report.md").unlink()
    assert cli.main(["campaign", "tiny", "--out", str(out), "--report-only"]) == 0
    assert (out / "report.md").read_text().split("## Throughput")[0] == report.split("## Throughput")[0]
    # the same folder is not overwritten without --resume
    assert cli.main(["campaign", "tiny", "--workers", "1", "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err


def test_same_seed_same_results_whatever_the_executor(tmp_path):
    c = load_campaign("tiny")
    serial = run_campaign(c, tmp_path / "serial", workers=1, progress=False, report=False)
    pool = run_campaign(c, tmp_path / "pool", workers=2, progress=False, report=False)
    assert serial.done == pool.done == c.n_runs
    a, b = load_rows(tmp_path / "serial"), load_rows(tmp_path / "pool")
    assert same_rows(a, b)
    assert len({r["worker"] for r in b}) == 2  # two processes did fly
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc, \
            distributed.Client(lc) as client:
        d = run_campaign(c, tmp_path / "dask", client=client, progress=False, report=False)
    assert d.done == c.n_runs
    assert same_rows(a, load_rows(tmp_path / "dask"))


def test_resume_after_interruption_loses_nothing(tmp_path, tiny_file):
    c = load_campaign(tiny_file())
    full = run_campaign(c, tmp_path / "full", workers=1, progress=False, report=False)
    part = run_campaign(c, tmp_path / "part", workers=1, progress=False, report=False, limit=2)
    assert part.done == 2
    with pytest.raises(CampaignStateError, match="--resume"):
        run_campaign(c, tmp_path / "part", workers=1, progress=False)
    # a run cut mid-line in the journal (killed while writing) is flown again, the rest is kept
    with open(tmp_path / "part" / JOURNAL, "a") as f:
        f.write('{"run_id": "hop_sih/00001/l1", "ind')
    rest = run_campaign(c, tmp_path / "part", workers=1, progress=False, report=False, resume=True)
    assert rest.flown == full.done - 2
    assert same_rows(load_rows(tmp_path / "full"), load_rows(tmp_path / "part"))
    meta = json.loads((tmp_path / "part" / "campaign.json").read_text())
    assert [s["runs"] for s in meta["sessions"]] == [2, 4]
    # another campaign is refused in the same folder
    other = load_campaign(tiny_file(seed=8))
    with pytest.raises(CampaignStateError, match="another --out"):
        run_campaign(other, tmp_path / "part", workers=1, progress=False, resume=True)


@pytest.mark.slow
def test_sigint_keeps_finished_runs_and_resume_completes(tmp_path, tiny_file):
    path = tiny_file(samples=6)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "offboard", "campaign", str(path), "--workers", "1", "--out", str(out),
           "--no-progress"]
    # the child takes Ctrl-C as a user's shell gives it: a runner that started the tests in the background of a
    # non-interactive shell has SIGINT ignored, which the child would inherit and then finish the campaign
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    journal = out / JOURNAL
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_text().count("\n") >= 2:
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    kept = load_rows(out)
    assert 2 <= len(kept) < 14 and "--resume" in err
    assert cli.main(["campaign", str(path), "--workers", "1", "--out", str(out), "--resume", "--no-progress"]) == 0
    done = load_rows(out)
    assert len(done) == 14
    assert same_rows([r for r in done if r["run_id"] in {k["run_id"] for k in kept}], kept)
    fresh = run_campaign(load_campaign(path), tmp_path / "fresh", workers=1, progress=False, report=False)
    assert fresh.done == 14 and same_rows(load_rows(tmp_path / "fresh"), done)
    assert os.path.exists(out / "report.md")


def test_a_changed_mission_is_not_resumed_into_old_results(tmp_path, tiny_file):
    path = tiny_file()
    run_campaign(load_campaign(path), tmp_path / "out", workers=1, progress=False, report=False, limit=1)
    m = tmp_path / "hop_sih.yaml"
    m.write_text(m.read_text().replace("A_t: -8.0", "A_t: -9.0"))
    with pytest.raises(CampaignStateError, match="mission hop_sih changed"):
        run_campaign(load_campaign(path), tmp_path / "out", workers=1, progress=False, resume=True)


def test_an_unreachable_scheduler_exits_3(tmp_path, capsys):
    pytest.importorskip("distributed")
    code = cli.main(["campaign", "tiny", "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "o"),
                     "--no-progress", "--connect-timeout", "2"])
    assert code == 3 and "Dask scheduler" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing written before the cluster answered


def test_a_bad_connect_timeout_is_refused(tmp_path, capsys):
    code = cli.main(["campaign", "tiny", "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "o"),
                     "--connect-timeout", "nan"])
    assert code == 2 and "--connect-timeout" in capsys.readouterr().err


def test_report_draws_the_stability_region_against_offboard_design(tmp_path, tiny_file):
    path = tiny_file(controllers=["l1"], samples=1, duration_s=2.0, nominal=False,
                     parameters={"A_t": {"grid": [-8.0, -48.0]}, "rate_hz": {"grid": [100]}})
    res = run_campaign(load_campaign(path), tmp_path / "out", workers=1, progress=False)
    rows = {r["p_A_t"]: r for r in load_rows(tmp_path / "out")}
    assert rows[-8.0]["outcome"] == "ok" and rows[-48.0]["outcome"] != "ok"  # far outside the stable interval
    assert (tmp_path / "out" / "hop_sih_stability_At_rate.png").stat().st_size > 5000
    pred = json.loads((tmp_path / "out" / "summary.json").read_text())["predicted_stable_A_t"]["hop_sih"]["100.0"]
    lo, hi = pred[0]
    assert lo < -8.0 < hi and not lo < -48.0  # offboard design agrees with both runs
    assert "stability region" in res.report.read_text()
