"""A live rig recorded to a dataset folder that irtrack-track --frames reads.

    <out>/<camera>/<set:06d>.png   one lossless PNG per camera and frame set (none where the
                                   camera's view was missing)
    <out>/timing.csv               set, camera, counter, camera_time_ns, host_time_s, exposure
    <out>/dataset.toml             created_by, fps (the rig's frame rate), cameras, frames

The folder is written beside `out` under a hidden name and renamed into place at the end,
also after Ctrl-C (what was recorded is kept; the summary says it was interrupted).
"""

from __future__ import annotations

import csv
import os
import shutil
from pathlib import Path

import cv2
import tomli_w

from irtrack.cameras.live import LiveRig
from irtrack.records.errors import OutputError
from irtrack.records.file_safety import check_folder

TIMING_COLUMNS = ("set", "camera", "counter", "camera_time_ns", "host_time_s", "exposure")


def check_record_folder(out: Path) -> None:
    """OutputError unless `out` is new or an empty folder (a recording replaces nothing)."""
    check_folder(out, "--out")
    if out.exists() and any(out.iterdir()):
        raise OutputError(f"--out {out} is not empty; record into a new folder so that nothing"
                          " in it is overwritten")


def record(live: LiveRig, n_sets: int, out: Path, progress: bool = False) -> dict:
    """Record n_sets frame sets of an opened LiveRig into `out`; returns the summary
    (sets, interrupted, per-camera report). Ctrl-C (or SIGTERM) ends the recording early:
    what was recorded is put in place and the summary says `interrupted`."""
    from tqdm import tqdm

    out = Path(out)
    check_record_folder(out)
    tmp = out.absolute().with_name(f".{out.name}.partial-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name in live.names:
        (tmp / name).mkdir()
    interrupted = False
    n = 0
    bar = tqdm(total=n_sets, desc="record", unit="set", disable=not progress)
    try:
        with open(tmp / "timing.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(TIMING_COLUMNS)
            try:
                for fs in live.frame_sets(n_sets):
                    for cam, g in fs.grabs.items():
                        ok, png = cv2.imencode(".png", g.image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
                        if not ok:
                            raise OutputError(f"cannot encode a frame of {cam} as PNG")
                        (tmp / cam / f"{fs.key:06d}.png").write_bytes(png.tobytes())
                        writer.writerow((fs.key, cam, g.counter, g.camera_time_ns or "",
                                         f"{g.host_time_s:.6f}",
                                         "" if g.exposure is None else g.exposure))
                    n += 1
                    bar.update(1)
            except KeyboardInterrupt:
                interrupted = True
        summary = {"sets": n, "interrupted": interrupted, "fps": live.rig.frame_rate_hz,
                   "cameras": live.report()}
        meta = {"dataset": {"created_by": "irtrack-cameras record", "fps": live.rig.frame_rate_hz,
                            "cameras": live.names, "frames": n}}
        (tmp / "dataset.toml").write_bytes(tomli_w.dumps(meta).encode())
        if out.exists():
            _move_into(tmp, out)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        bar.close()
    return summary


def _move_into(tmp: Path, out: Path) -> None:
    """An existing empty `out`: the recording's entries moved into it."""
    for entry in tmp.iterdir():
        os.replace(entry, out / entry.name)
    tmp.rmdir()
