"""`formation-ros animate`: a GIF (or an MP4) whose frames show the robots where the
recording says they are, moving; clear one-line errors otherwise."""
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from formation_ros.animate import AnimateError, animate_run, frame_times
from formation_ros.core.visual import robot_colour


def cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "formation_ros.cli", *args], capture_output=True, text=True,
                          timeout=300, env=env)


def test_frame_times_are_evenly_spaced_and_end_on_the_last_sample():
    times = np.arange(0, 1251) * 0.02
    ft, idx = frame_times(times, fps=10, speed=2.0)
    assert len(ft) == 126 and ft[0] == 0.0 and ft[-1] == pytest.approx(25.0)
    np.testing.assert_allclose(np.diff(ft), 0.2)
    assert idx[0] == 0 and idx[-1] == 1250 and np.all(times[idx] <= ft + 1e-9)
    ft, idx = frame_times(np.array([0.0, 0.3, 0.7]), fps=1, speed=0.5)
    assert list(ft) == [0.0, 0.5, 0.7] and list(idx) == [0, 1, 2]
    with pytest.raises(AnimateError, match="--fps"):
        frame_times(times, fps=0, speed=1)


@pytest.fixture(scope="module")
def gif(paper_view_bag, tmp_path_factory):
    from formation_ros.recording.recorded import load_recorded_run

    bag, _ = paper_view_bag
    run = load_recorded_run(bag)
    out = tmp_path_factory.mktemp("anim") / "paper.gif"
    anim = animate_run(out, run.times, run.poses, run.names, run.scenario.law,
                       min_clearance=run.scenario.min_clearance, fps=8, speed=2.5, size=400)
    return out, anim, run


def frames_of(path):
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        return [np.asarray(f.convert("RGB"), dtype=int) for f in ImageSequence.Iterator(im)]


def near_colour(frame, px, py, rgb, radius=3, tol=40):
    """Whether a pixel within ``radius`` of (px, py) has the colour ``rgb`` (0..1)."""
    c, r = int(round(px)), int(round(py))
    h, w, _ = frame.shape
    patch = frame[max(0, r - radius):min(h, r + radius + 1), max(0, c - radius):min(w, c + radius + 1)]
    want = np.array(rgb) * 255
    return bool(np.any(np.all(np.abs(patch - want) <= tol, axis=-1)))


def test_gif_frames_show_each_robot_where_the_recording_has_it(gif):
    out, anim, run = gif
    frames = frames_of(out)
    assert len(frames) == anim.frames == 1 + int(run.times[-1] / (2.5 / 8))
    assert frames[0].shape == (400, 400, 3)
    checked = 0
    for f in list(range(0, len(frames), 5)) + [len(frames) - 1]:
        k = anim.indices[f]
        pix = [anim.to_pixel(*run.poses[k, i, :2]) for i in range(len(run.names))]
        for i, name in enumerate(run.names):
            # a robot drawn later (on top) within a body's width hides it: not checked there
            if any(np.hypot(pix[j][0] - pix[i][0], pix[j][1] - pix[i][1]) < 12 for j in range(i + 1, len(pix))):
                continue
            assert near_colour(frames[f], *pix[i], robot_colour(name, i)), (f, name)
            checked += 1
    assert checked >= 40  # of 6 x 18 frames: on the small circle the others hide under a neighbour
    # the robots move: where a robot starts, its colour is gone at the end (its trail is lighter
    # and thinner than its body, which has moved 3 m away)
    moved = 0
    for i, name in enumerate(run.names):
        x0, y0, _ = run.poses[0, i]
        px, py = anim.to_pixel(x0, y0)
        assert near_colour(frames[0], px, py, robot_colour(name, i), radius=1, tol=10)
        moved += not near_colour(frames[-1], px, py, robot_colour(name, i), radius=1, tol=10)
    assert moved == len(run.names)
    # the frames differ from one to the next (the robots and the time stamp change)
    diffs = [np.count_nonzero(np.any(a != b, axis=-1)) for a, b in zip(frames[:20], frames[1:21])]
    assert min(diffs) > 30


def test_gif_shows_the_target_circle_and_the_obstacle(gif):
    out, anim, run = gif
    last = frames_of(out)[-1]
    law = run.scenario.law
    ox, oy = law.obstacle_centers[0]
    cx, cy = anim.to_pixel(ox, oy)
    assert np.all(np.abs(last[int(cy), int(cx)] - 0.80 * 255) < 20)  # the grey obstacle disc
    white = np.array([255, 255, 255])
    bx, by = anim.to_pixel(ox, oy + law.obstacle_radii[0] * 0.5 + law.obstacle_radii[0])  # outside it, above
    assert np.all(np.abs(last[int(by), int(bx)] - white) < 20)


@pytest.mark.processes
def test_animate_command_gif_and_errors(paper_view_bag, tmp_path):
    bag, _ = paper_view_bag
    out = tmp_path / "run.gif"
    r = cli("animate", str(bag), "-o", str(out), "--fps", "4", "--speed", "5", "-q")
    assert r.returncode == 0, r.stderr
    assert "animate: wrote 21 frames" in r.stderr and len(frames_of(out)) == 21
    r = cli("animate", str(bag), "-o", str(tmp_path / "run.avi"))
    assert r.returncode == 2 and "the format is chosen by the extension: .gif or .mp4" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = cli("animate", str(bag), "-o", str(tmp_path / "x.gif"), "--fps", "0")
    assert r.returncode == 2 and "--fps: must be > 0" in r.stderr and "Traceback" not in r.stderr
    for name in ("x.gif", "x.mp4"):  # refused before any frame is drawn
        r = cli("animate", str(bag), "-o", f"/nonexistent_dir/{name}")
        assert r.returncode == 2 and "cannot write /nonexistent_dir" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    # no ffmpeg on PATH: one line that says what to do
    bare = tmp_path / "bin"
    bare.mkdir()
    env = dict(os.environ, PATH=str(bare))
    r = cli("animate", str(bag), "-o", str(tmp_path / "run.mp4"), env=env)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "writing .mp4 needs the ffmpeg program, which is not on PATH" in r.stderr
    assert not (tmp_path / "run.mp4").exists()


@pytest.mark.processes
@pytest.mark.skipif(shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None,
                    reason="ffmpeg is not installed (apt install ffmpeg): the MP4 path needs it")
def test_animate_command_mp4_with_ffmpeg(paper_view_bag, tmp_path):
    import json

    bag, _ = paper_view_bag
    out = tmp_path / "run.mp4"
    r = cli("animate", str(bag), "-o", str(out), "--fps", "4", "--speed", "5", "-q")
    assert r.returncode == 0, r.stderr
    probe = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
                            "stream=nb_read_frames,width,height,codec_name", "-of", "json", str(out)],
                           capture_output=True, text=True, timeout=60)
    stream = json.loads(probe.stdout)["streams"][0]
    assert stream["codec_name"] == "h264" and int(stream["nb_read_frames"]) == 21
    assert (stream["width"], stream["height"]) == (480, 480)
