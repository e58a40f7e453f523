"""The bad-files corpus (tests/data/bad_files/): broken missions, vehicles and scenarios. Each is refused
with exit code 2 and a message that names the offending field, before anything is sent to the vehicle:
a UDP socket standing in for the autopilot (``--connect udpout:...``) receives not one datagram."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from offboard import fly

DATA = Path(__file__).resolve().parents[1] / "data" / "bad_files"
HOVER = Path(__file__).resolve().parents[2] / "missions" / "hover.yaml"

# file -> (how it is passed, words the refusal must contain: the field and what is wrong)
CORPUS = {
    "mission_rate_not_a_number.yaml": ("mission", "rate_hz: expected a number, got 'fast'"),
    "mission_nan_gain.yaml": ("mission", "gains.A_t: expected a finite number, got nan"),
    "mission_unstable_gains.yaml": ("mission", "refused by the pre-arm design check"),
    "mission_outside_geofence.yaml": ("mission", "trajectory: leaves the geofence"),
    "mission_beyond_thrust.yaml": ("mission", "trajectory: needs 19.2 N of thrust"),
    "mission_negative_duration.yaml": ("mission", "trajectory.duration_s: expected a number > 0.0"),
    "mission_unknown_key.yaml": ("mission", "bogus_key: unknown field"),
    "mission_missing_trajectory.yaml": ("mission", "trajectory: is required"),
    "mission_not_yaml.yaml": ("mission", "(file): not valid YAML at line 2"),
    "mission_binary.yaml": ("mission", "(file): not text (UTF-8)"),
    "mission_yaml_bomb.yaml": ("mission", "(file): more than 100000 values once its aliases are expanded"),
    "vehicle_negative_mass.yaml": ("vehicle", "mass_kg: expected a number > 0.0, got -1.0"),
    "vehicle_nan_inertia.yaml": ("vehicle", "inertia: expected a list of 3 finite numbers"),
    "vehicle_missing_thrust_model.yaml": ("vehicle", "thrust_model: is required"),
    "scenario_negative_mass.yaml": ("scenario", "mass_kg: got -2.0, expected a number > 0"),
    "scenario_yaml_bomb.yaml": ("scenario", "expected at most 100000 values once its aliases are expanded"),
}


def _refused(tmp_path: Path, argv: list[str], capsys) -> str:
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the "autopilot"
    listener.bind(("127.0.0.1", 0))
    listener.setblocking(False)
    try:
        port = listener.getsockname()[1]
        code = fly.main([*argv, "--connect", f"udpout:127.0.0.1:{port}", "--wait-s", "1",
                         "--log", str(tmp_path / "logs")])
        with pytest.raises(BlockingIOError):
            listener.recvfrom(65535)  # nothing was sent
    finally:
        listener.close()
    err = capsys.readouterr()
    assert code == 2, err
    return err.out + err.err


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_every_bad_file_is_refused_naming_the_field(tmp_path, capsys, name):
    how, words = CORPUS[name]
    path = str(DATA / name)
    argv = {"mission": [path], "vehicle": [str(HOVER), "--vehicle", path],
            "scenario": [str(HOVER), "--scenario", path]}[how]
    if how == "scenario":  # the scenario is the emulator's: without --connect, nothing is started either
        code = fly.main([*argv, "--log", str(tmp_path / "logs")])
        out = capsys.readouterr()
        assert code == 2
        text = out.out + out.err
    else:
        text = _refused(tmp_path, argv, capsys)
    assert words in text, text


def test_the_corpus_is_complete():
    assert sorted(p.name for p in DATA.glob("*.yaml")) == sorted(CORPUS)


def test_a_huge_file_is_refused_before_it_is_read(tmp_path, capsys):
    big = tmp_path / "huge.yaml"
    big.write_text("name: x\ndescription: " + "y" * (2 << 20) + "\n")
    text = _refused(tmp_path, [str(big)], capsys)
    assert "(file): " in text and "too large for a mission or vehicle file" in text
