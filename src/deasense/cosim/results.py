"""Co-simulation results: time series of named signals, saved as CSV or compressed .npz.

File layouts (both read back by :meth:`Result.load`, metadata included):

* CSV: a header line ``time,<names>``, one line per row (``%.17g``: exact), and a last
  line ``# meta: <JSON>`` with ``Result.meta``;
* .npz (:meth:`Result.save_npz`): ``time``, ``signal:<name>`` arrays and ``meta`` (JSON);
* streamed .npz (:class:`RowWriter`, written chunk by chunk during a run): ``names``
  (JSON list, ``time`` first), ``rows_000000``, ``rows_000001``, ... (2-D arrays, one
  column per name) and ``meta`` (JSON, written when the run ends).
"""
from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field

import numpy as np

META_PREFIX = "# meta: "


@dataclass
class Result:
    """The recorded outputs of one co-simulation, one row per recorded point.

    Row k holds every signal at ``time[k]``; row 0 is the state after initialization.

    Attributes
    ----------
    time : numpy.ndarray, shape (n,)
        [s] the recorded communication points.
    signals : dict of str to numpy.ndarray, shape (n,)
        ``"component.variable"`` -> values in the variable's SI unit (see the model
        descriptions); ``result["plant.d"]`` is the same as ``result.signals["plant.d"]``.
    meta : dict
        the run's description (master, experiment, step size, stop time, output interval,
        parameters applied): the one layout of :mod:`deasense.cosim.recording`.
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time":
            return self.time
        return self.signals[name]

    def __contains__(self, name: str) -> bool:
        return name == "time" or name in self.signals

    @property
    def names(self) -> list[str]:
        return list(self.signals)

    def save_csv(self, path) -> None:
        """Write ``path`` as CSV: a header ``time,<names>``, one row per point (17 digits),
        and the meta as a last comment line (read back by :meth:`load`)."""
        names = self.names
        data = np.column_stack([self.time] + [self.signals[n] for n in names])
        with open(path, "w") as f:
            np.savetxt(f, data, delimiter=",", header=",".join(["time"] + names), comments="",
                       fmt="%.17g")
            f.write(META_PREFIX + json.dumps(self.meta) + "\n")

    def save_npz(self, path) -> None:
        """Write ``path`` as a compressed NPZ (arrays ``time`` and ``signal:<name>``, ``meta``)."""
        np.savez_compressed(path, time=self.time, meta=json.dumps(self.meta),
                            **{f"signal:{n}": v for n, v in self.signals.items()})

    @classmethod
    def load(cls, path) -> "Result":
        """A result saved by :meth:`save_csv`, :meth:`save_npz` or streamed by a master."""
        path = str(path)
        if path.endswith(".csv"):
            data = np.genfromtxt(path, delimiter=",", names=True, deletechars="", comments="#")
            names = list(data.dtype.names)
            data = np.atleast_1d(data)
            return cls(np.asarray(data["time"]), {n: np.asarray(data[n]) for n in names[1:]},
                       _csv_meta(path))
        with np.load(path) as z:
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
            if "names" in z.files:                       # streamed
                names = json.loads(str(z["names"]))
                chunks = sorted(k for k in z.files if k.startswith("rows_"))
                data = (np.concatenate([z[k] for k in chunks]) if chunks
                        else np.empty((0, len(names))))
                return cls(data[:, 0].copy(), {n: data[:, j].copy() for j, n in enumerate(names)
                                               if j > 0}, meta)
            signals = {k[len("signal:"):]: z[k] for k in z.files if k.startswith("signal:")}
            return cls(z["time"], signals, meta)


def _csv_meta(path) -> dict:
    """The ``# meta:`` line at the end of a CSV ({} if the last line is not one)."""
    prefix = META_PREFIX.encode()
    with open(path, "rb") as f:
        f.seek(0, os.SEEK_END)
        pos = f.tell()
        tail = b""
        while pos > 0:                       # read backwards until the last line is whole
            step = min(1 << 16, pos)
            pos -= step
            f.seek(pos)
            tail = f.read(step) + tail
            body = tail.rstrip(b"\r\n")
            k = body.rfind(b"\n")
            if k >= 0 or pos == 0:
                last = body[k + 1:]
                return json.loads(last[len(prefix):].decode()) if last.startswith(prefix) else {}
    return {}


class RowWriter:
    """Append rows to a .csv or a streamed .npz during a run (see the module docstring)."""

    def __init__(self, path, names):
        self.path = os.fspath(path)
        self.names = list(names)
        self._chunk = 0
        if not self.path.endswith((".csv", ".npz")):
            raise ValueError(f"stream_to {self.path!r}: the file must end in .npz or .csv")
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        if self.path.endswith(".csv"):
            self._csv = open(self.path, "w")
            self._csv.write(",".join(self.names) + "\n")
            self._zip = None
        elif self.path.endswith(".npz"):
            self._csv = None
            self._zip = zipfile.ZipFile(self.path, "w", compression=zipfile.ZIP_DEFLATED,
                                        allowZip64=True)
            self._put("names", json.dumps(self.names))
        else:
            raise ValueError(f"stream_to {self.path!r}: the file must end in .npz or .csv")

    def _put(self, name, array) -> None:
        with self._zip.open(name + ".npy", "w", force_zip64=True) as f:
            np.lib.format.write_array(f, np.asarray(array), allow_pickle=False)

    def write(self, rows: np.ndarray) -> None:
        """Append rows (2-D, one column per name)."""
        if self._csv is not None:
            np.savetxt(self._csv, rows, delimiter=",", fmt="%.17g")
        else:
            self._put(f"rows_{self._chunk:06d}", rows)
        self._chunk += 1

    def close(self, meta: dict | None) -> None:
        """Write ``meta`` (unless None) and close the file."""
        if self._csv is not None:
            if meta is not None:
                self._csv.write(META_PREFIX + json.dumps(meta) + "\n")
            self._csv.close()
            self._csv = None
        elif self._zip is not None:
            if meta is not None:
                self._put("meta", json.dumps(meta))
            self._zip.close()
            self._zip = None
