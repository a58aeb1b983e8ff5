"""Fixtures shared by the tests of irtrack's stages."""

import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from irtrack.records.rig import RigArrays
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import default_layout, marker_positions_world


@pytest.fixture(scope="module")
def rig_scene():
    """The default rig, its RigArrays, the wing's 27 markers (12 z values in -5..5 mm) [mm],
    its distortion rows: (RigArrays, X (27, 3), dist_rows (5, 5), Rig)."""
    rig = default_rig()
    ra = RigArrays.from_rig(rig)
    X = marker_positions_world(default_layout(), np.linspace(-5, 5, 12))
    return ra, X, ra.dist_rows, rig


@pytest.fixture
def natnet_serve():
    """Run `irtrack-serve ARGS` on a free loopback command port and collect what the PyPI
    natnet client receives: call(args, n_frames, timeout_s) -> (frames, models, returncode,
    server output). The model definitions are requested once the server is up."""
    from natnet import NatNetClient

    def run(args, n_frames, timeout_s):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        cmd = [sys.executable, "-m", "irtrack.cli.serve", *args, "--command-port", str(port),
               "--data-port", "0"]
        server = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True)
        frames, models = [], []
        try:
            line = server.stdout.readline()
            while line and "NatNet 3.1 on 127.0.0.1" not in line:  # warnings come first
                line = server.stdout.readline()
            if line:
                c = NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                                 command_port=port, data_port=0, use_multicast=False)
                c.on_data_frame_received_event.handlers.append(frames.append)
                c.on_data_description_received_event.handlers.append(models.append)
                with c:
                    c.request_modeldef()
                    t0 = time.monotonic()
                    while len(frames) < n_frames and time.monotonic() - t0 < timeout_s:
                        c.update_sync()
                        time.sleep(0.005)
        finally:
            server.terminate()
            tail = server.communicate(timeout=10)[0]
        return frames, models, server.returncode, tail

    return run
