"""Property-based fuzzing (Hypothesis) of the recording readers: a small real recording,
cut short and with bits flipped, fed to read_bag, load_recorded_run, report and recover.

The properties: no exception escapes (a refusal is one line, exit code 2; a reading is
an honest verdict, exit 0 or 3), no claim PASSes over a sample that was refused or a
figure that is not finite, every pose scored is one that was recorded, and recover
never changes its input.
"""
import contextlib
import io
import json
import os
import uuid

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_ros.cli import main
from formation_ros.core.simulation import simulate
from formation_ros.recording.bag import BagError, read_bag, recover
from formation_ros.recording.recorded import load_recorded_run
from helpers import write_odometry_bag


@pytest.fixture(scope="module")
def small(paper, tmp_path_factory):
    """One second of the paper run headless, recorded in small chunks: (bytes, {stamp ns: poses})."""
    sc = paper.with_values(duration=1.0)
    tr = simulate(sc)
    k = sc.substeps
    stamps = np.round(tr.times[::k] * 1e9).astype(np.int64)
    folder = tmp_path_factory.mktemp("fuzz")
    path = write_odometry_bag(folder / "small.mcap", sc, stamps, tr.poses[::k], chunk_size=3000)
    return path.read_bytes(), dict(zip(stamps.tolist(), tr.poses[::k])), folder


def damaged(data: bytes, cut: int, flips) -> bytes:
    out = bytearray(data[:cut])
    for pos, bit in flips:
        if out:
            out[pos % len(out)] ^= 1 << bit
    return bytes(out)


damage = st.tuples(st.integers(0, 10**6), st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 7)), max_size=6))


def cli(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def a_file(folder, data: bytes):
    path = folder / f"{uuid.uuid4().hex}.mcap"
    path.write_bytes(data)
    return path


@settings(max_examples=40, deadline=10_000)
@given(damage)
def test_report_of_a_damaged_recording_is_one_line_or_an_honest_verdict(small, how):
    data, recorded, folder = small
    cut, flips = how
    path = a_file(folder, damaged(data, min(cut, len(data)), flips))
    code, out, err = cli("report", str(path), "--json", "-q")
    assert "Traceback" not in err
    if code == 2:
        assert out == "" and len(err.strip().splitlines()) == 1 and err.startswith("formation-ros: error: ")
        return
    assert code in (0, 3), (code, err)
    rep = json.loads(out)
    rec = rep["recording"]
    passed = [name for name, c in rep["claims"].items() if c["pass"]]
    if rec["refused"]:
        assert not passed, "a claim PASSed over refused samples"
    if not all(r["finite"] for r in rep["robots"]):
        assert not passed, "a claim PASSed over a figure that is not finite"
    assert (code == 3) == bool(rec["degraded"])
    run = load_recorded_run(path)  # what was scored was recorded, bit for bit
    if run.mode == "lockstep":  # stamps are the simulated time
        for t, pose in zip(run.times, run.poses):
            ns = int(round(t * 1e9))
            assert ns in recorded and np.array_equal(recorded[ns][:, :2], pose[:, :2]), t
    os.unlink(path)


@settings(max_examples=40, deadline=10_000)
@given(damage)
def test_readers_and_recover_refuse_in_one_line_and_keep_their_input(small, how):
    data, _, folder = small
    cut, flips = how
    bad = damaged(data, min(cut, len(data)), flips)
    path = a_file(folder, bad)
    for reader in (read_bag, load_recorded_run):
        try:
            reader(path)
        except BagError as err:
            assert "\n" not in str(err)
    out = folder / f"{uuid.uuid4().hex}-fixed.mcap"
    try:
        n, _ = recover(path, out)
    except BagError as err:
        assert "\n" not in str(err) and not out.exists()
    else:
        again = read_bag(out)  # a finished file holding what was readable
        assert again.complete and len(again.messages) == n
        os.unlink(out)
    assert path.read_bytes() == bad, "recover changed its input"
    code, _, err = cli("recover", str(path), "-o", str(path))
    assert code == 2 and "is the file to recover" in err and path.read_bytes() == bad
    assert not [f for f in os.listdir(folder) if f.endswith(".part")]
    os.unlink(path)
