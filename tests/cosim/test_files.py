"""Files whole or not at all, modes from the umask, one process per run folder (deasense.files)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from deasense.cosim.results import Result
from deasense.files import FolderInUse, atomic_open, atomic_path, atomic_write, lock_folder

SRC = Path(__file__).resolve().parents[2] / "src"


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_modes_follow_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        atomic_write(tmp_path / "a.json", "{}")
        with atomic_path(tmp_path / "b.png") as tmp:
            Path(tmp).write_bytes(b"x")
        Result(np.arange(3.0), {"x.y": np.ones(3)}, {}).save_npz(tmp_path / "c.npz")
        Result(np.arange(3.0), {"x.y": np.ones(3)}, {}).save_csv(tmp_path / "d.csv")
        with open(tmp_path / "plain", "w"):
            pass
    finally:
        os.umask(old)
    want = (tmp_path / "plain").stat().st_mode & 0o777
    assert want == 0o666 & ~umask
    for name in ("a.json", "b.png", "c.npz", "d.csv"):
        assert (tmp_path / name).stat().st_mode & 0o777 == want, name


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "table.csv"
    target.write_text("old\n")
    with pytest.raises(RuntimeError):
        with atomic_open(target, "w") as f:
            f.write("new, half")
            raise RuntimeError("the writer failed")
    assert target.read_text() == "old\n" and os.listdir(tmp_path) == ["table.csv"]
    with atomic_open(target, "w") as f:
        f.write("new\n")
    assert target.read_text() == "new\n" and os.listdir(tmp_path) == ["table.csv"]


SAVER = r"""
import sys, numpy as np
from deasense.cosim.results import Result
r = Result(np.arange(2e6), {"a.b": np.random.default_rng(1).random(2_000_000)}, {})
print("saving", flush=True)
while True:
    r.save_npz(sys.argv[1])
"""


def test_a_kill_while_saving_never_leaves_a_half_written_npz(tmp_path):
    """An .npz rewritten in a loop and killed at random moments: the target always loads."""
    target = tmp_path / "r.npz"
    Result(np.arange(3.0), {"a.b": np.zeros(3)}, {"first": True}).save_npz(target)
    env = dict(os.environ, PYTHONPATH=str(SRC))
    rng = np.random.default_rng(7)
    for _ in range(4):
        p = subprocess.Popen([sys.executable, "-c", SAVER, str(target)], stdout=subprocess.PIPE,
                             text=True, env=env)
        assert p.stdout.readline().strip() == "saving"
        time.sleep(rng.uniform(0.05, 1.5))
        p.send_signal(signal.SIGKILL)
        p.wait()
        back = Result.load(target)                     # the old or the new, never a mix
        assert len(back.time) in (3, 2_000_000)
    # at most the hidden temporary file of the write that was killed
    assert all(n == "r.npz" or n.startswith(".r.npz.") for n in os.listdir(tmp_path))


HOLDER = r"""
import sys, time
from deasense.files import lock_folder
with lock_folder(sys.argv[1]):
    print("holding", flush=True)
    time.sleep(60)
"""


def test_a_folder_in_use_by_another_process_is_refused_until_it_ends(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(SRC))
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(tmp_path)], stdout=subprocess.PIPE,
                         text=True, env=env)
    try:
        assert p.stdout.readline().strip() == "holding"
        with pytest.raises(FolderInUse) as info:
            with lock_folder(tmp_path):
                pass
        text = str(info.value)
        assert text.startswith(f"{tmp_path} is in use by another run (pid {p.pid}, since ")
        assert "\n" not in text
    finally:
        p.send_signal(signal.SIGKILL)                  # no clean-up: the kernel drops the lock
        p.wait()
    with lock_folder(tmp_path):                        # free again, no stale lock
        with pytest.raises(FolderInUse):               # and held against this process too
            with lock_folder(tmp_path):
                pass


def test_two_runs_cannot_stream_into_one_file(tmp_path, built):
    from deasense.cosim.results import RowWriter
    first = RowWriter(tmp_path / "s.csv", ["time", "a"])
    try:
        with pytest.raises(FolderInUse, match="being written by another run"):
            RowWriter(tmp_path / "s.csv", ["time", "a"])
        with pytest.raises(FolderInUse):
            a = RowWriter(tmp_path / "s.f64", ["time", "a"])
            try:
                RowWriter(tmp_path / "s.f64", ["time", "a"])
            finally:
                a.close({}, True)
    finally:
        first.close({}, True)
