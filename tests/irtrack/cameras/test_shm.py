"""acquisition = "processes": a grab process per camera, frames handed over in shared memory
(irtrack.cameras.shm): the frames as recorded, read in place, drops counted, no segment
left in /dev/shm after a normal end, Ctrl-C or the reader killed."""

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from irtrack.cameras import shm
from irtrack.cameras.live import LiveRig
from irtrack.cameras.rig_file import RigFile
from irtrack.cameras.shm import FREE, HELD, Ring, _claim
from irtrack.io.framesource import FrameSource


def process_rig(dataset, path, cams=("cam0", "cam1", "cam2")):
    path.write_text('[rig]\nframe_rate_hz = 50.0\nacquisition = "processes"\nqueue = 4\n'
                    + "".join(f'[cameras.{c}]\nbackend = "folder"\npath = "{dataset / c}"\n'
                              'trigger = "software"\n' for c in cams))
    return path


@pytest.fixture
def made(monkeypatch):
    """The names of the segments this process makes (a list filled as they are made), so
    that a test counts its own and never another process's (a suite run beside another)."""
    names = []

    class Recorded(shm.Segment):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            names.append(self.name.lstrip("/"))

    monkeypatch.setattr(shm, "Segment", Recorded)
    return names


def left(names) -> list[str]:
    return [n for n in names if os.path.exists(f"/dev/shm/{n}")]


def test_ring_drops_the_oldest_frame_and_counts_it():
    """4 slots: free slots first; full: the oldest filled (smallest sequence) is taken and
    one drop counted; every slot held by the reader: no slot, the new frame dropped."""
    ring = Ring(mp.get_context("spawn"), 4)
    for seq in range(4):
        slot = _claim(ring)
        assert slot == seq
        ring.state[slot] = seq + 10
    assert ring.drops.value == 0
    ring.state[2] = 5  # slot 2 holds the oldest frame
    assert _claim(ring) == 2 and ring.drops.value == 1
    for i in range(4):
        ring.state[i] = HELD
    assert _claim(ring) is None and ring.drops.value == 2
    ring.state[1] = FREE
    assert _claim(ring) == 1 and ring.drops.value == 2


@pytest.mark.medium
def test_processes_give_the_recorded_frames_in_place_and_leave_no_segment(camera_dataset,
                                                                          tmp_path, made):
    """3 folder cameras on software trigger, each in its own process: 12 frame sets, every
    image equal to the dataset's pixel for pixel and a view on shared memory (not a copy),
    0 drops; after close no segment is left, and the last set's frames, still held, read
    as they were (the mapping lives with its views)."""
    rig = RigFile.load(process_rig(camera_dataset, tmp_path / "rig.toml"))
    source = FrameSource(camera_dataset)
    with LiveRig(rig) as live:
        sets = 0
        for fs in live.frame_sets():
            assert not fs.missing
            for cam, g in fs.grabs.items():
                assert not g.image.flags.owndata and g.slot is not None
                assert np.array_equal(g.image, source.read(g.exposure, cam))
            sets += 1
        report = live.report()
        assert len(left(made)) == len(made) == 3
        kept = fs
    assert sets == len(source.frames) == 12
    for cam, g in kept.grabs.items():
        assert np.array_equal(g.image, source.read(g.exposure, cam))
    assert all(r["drops"] == 0 and r["queue_drops"] == 0 for r in report.values())
    assert left(made) == []


@pytest.mark.medium
def test_a_refused_setting_in_a_grab_process_is_one_error_naming_the_camera(camera_dataset,
                                                                            tmp_path, made):
    """cam0 opens (its segment made), cam1 refuses its exposure: one error naming cam1, and
    cam0's segment is gone."""
    from irtrack.records.errors import ConfigError

    path = process_rig(camera_dataset, tmp_path / "rig.toml", ("cam0", "cam1"))
    path.write_text(path.read_text() + "exposure_us = 500.0\n")  # cam1's section is last
    with pytest.raises(ConfigError, match="camera cam1 .*refuses exposure_us"):
        LiveRig(RigFile.load(path)).open()
    assert len(made) == 1 and left(made) == []


READER = textwrap.dedent("""
    import sys, time
    from irtrack.cameras.live import LiveRig
    from irtrack.cameras.rig_file import RigFile

    if __name__ == "__main__":
        with LiveRig(RigFile.load(sys.argv[1])) as live:
            for fs in live.frame_sets():
                print(" ".join(s.name for s in live.procs.segments), flush=True)
                time.sleep(60)
""")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_no_segment_is_left_after_ctrl_c_or_the_reader_killed(camera_dataset, tmp_path, sig):
    """A reader holding its first frame set gets SIGINT (Ctrl-C: it closes the rig) or
    SIGKILL (nothing runs in it: multiprocessing's resource tracker unlinks the segments
    and the grab processes, their parent gone, stop): within 10 s no segment is left."""
    rig = process_rig(camera_dataset, tmp_path / "rig.toml")
    script = tmp_path / "reader.py"
    script.write_text(READER)
    proc = subprocess.Popen([sys.executable, str(script), str(rig)], stdout=subprocess.PIPE,
                            text=True)
    names = proc.stdout.readline().split()
    assert len(names) == 3 and set(names) <= {n.lstrip("/") for n in os.listdir("/dev/shm")}
    proc.send_signal(sig)
    proc.wait(timeout=20)
    t0 = time.monotonic()
    while any(os.path.exists(f"/dev/shm/{n}") for n in names) and time.monotonic() - t0 < 10:
        time.sleep(0.1)
    assert not any(os.path.exists(f"/dev/shm/{n}") for n in names)


@pytest.mark.medium
def test_grab_processes_start_together_so_sets_hold_one_exposure(camera_dataset, tmp_path):
    """Three realtime fake cameras (one PTP clock, hardware-trigger timing at 50 Hz), each
    spawned in its own process (their imports take different times): started at one host
    time, every set's frames carry one exposure timestamp (to 1 us), 20 sets in a row."""
    path = tmp_path / "rig.toml"
    path.write_text('[rig]\nframe_rate_hz = 50.0\nacquisition = "processes"\nqueue = 4\n'
                    + "".join(f'[cameras.{c}]\nbackend = "fake"\npath = "{camera_dataset / c}"\n'
                              f'trigger = "line1"\nptp = true\n[cameras.{c}.extra]\n'
                              "realtime = true\npreload = true\n"
                              for c in ("cam0", "cam1", "cam2")))
    with LiveRig(RigFile.load(path)) as live:
        sets = list(live.frame_sets(20))
    assert len(sets) == 20
    for fs in sets:
        stamps = [g.camera_time_ns for g in fs.grabs.values()]
        assert len(stamps) == 3 and max(stamps) - min(stamps) <= 1000, fs.key


@pytest.mark.medium
def test_refused_realtime_priority_in_a_grab_process_is_one_note_and_the_run_goes_on(
        camera_dataset, tmp_path, monkeypatch, capsys):
    """Realtime asked for, SCHED_FIFO refused inside the grab processes (EPERM, as without
    CAP_SYS_NICE; the spawned children load a sitecustomize that refuses it): record gives
    every frame set with no view missing, prints the refusal on ONE line, and its JSON says
    the run went at normal priority."""
    import json

    from irtrack.cli.cameras import main as cameras_main

    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(textwrap.dedent("""\
        import errno, os

        def _refuse(*_):
            raise PermissionError(errno.EPERM, "Operation not permitted")

        os.sched_setscheduler = _refuse
        """))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(hook), *filter(None, [os.environ.get("PYTHONPATH")])]))
    rig = process_rig(camera_dataset, tmp_path / "cameras.toml")
    assert cameras_main(["record", "--rig", str(rig), "--frames", "12", "--out",
                         str(tmp_path / "rec"), "--json", str(tmp_path / "r.json"),
                         "--priority", "realtime", "--quiet"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "priority" in line]
    assert len(err) == 1 and "realtime priority refused (Operation not permitted)" in err[0], err
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["sets"] == 12 and doc["priority"] == "normal"
    assert all(c["frames"] == 12 and c["drops"] == 0 for c in doc["cameras"].values())


def test_a_grab_process_wakes_the_reader_once_per_frame_set():
    """`_wakes`: a filled slot wakes the reader once every ring it waits for has one (the
    set is there) or when its own ring holds two (another camera silent); slots the reader
    holds do not count as filled, rings it has the set's frame of are not waited for."""
    ctx = mp.get_context("spawn")
    rings = [Ring(ctx, 4) for _ in range(3)]
    states = [r.state for r in rings]
    every = [1, 1, 1]
    rings[0].state[0] = 0
    assert not shm._wakes(rings[0], states, every)
    rings[1].state[2] = 0
    rings[2].state[1] = HELD
    assert not shm._wakes(rings[1], states, every)
    assert shm._wakes(rings[1], states, [1, 1, 0])  # ring 2's frame of the set is taken
    rings[2].state[3] = 5
    assert shm._wakes(rings[2], states, every)
    rings[1].state[2] = FREE
    rings[0].state[1] = 1
    assert shm._wakes(rings[0], states, every)
