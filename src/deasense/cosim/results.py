"""Co-simulation results: time series of named signals, saved as CSV, .npz or a raw stream.

File layouts (all read back by :meth:`Result.load`, metadata included):

* CSV: a header line ``time,<names>``, one line per row (``%.17g``: exact), and a last
  line ``# meta: <JSON>`` with ``Result.meta``;
* .npz (:meth:`Result.save_npz`): ``time``, ``signal:<name>`` arrays and ``meta`` (JSON);
* raw stream (:class:`RawStream`, written during a run, readable whatever happens to the
  run): ``<name>.f64``, the rows appended as little-endian float64, one column per name
  (``time`` first), C order, readable by plain numpy as
  ``np.fromfile(path, "<f8").reshape(-1, width)``; and the sidecar ``<name>.f64.json``
  (``names``, ``width``, ``dtype``, ``meta``, ``complete``), written whole before the
  first row and again when the stream is closed.  A kill at any moment leaves every
  row up to the last flush readable (a partly written last row is dropped); until closed
  properly the sidecar says ``"complete": false``;
* streamed .npz (``stream_to="x.npz"``): a raw stream ``x.npz.f64`` during the run, turned
  into ``x.npz`` (``names`` (JSON list, ``time`` first), ``rows_000000``, ``rows_000001``,
  ... 2-D arrays, and ``meta``) when it is closed, chunk by chunk (memory stays flat);
  after a kill the raw stream is what remains and ``Result.load("x.npz")`` reads it.

Every file is written whole or not at all (:mod:`deasense.files`) except the streams,
which are readable up to their last flush instead.  A file that cannot be read is a
:class:`ResultFileError` with a one-line message naming it; NaN or non-numeric cells of
a CSV are counted in a :class:`ResultFileWarning`.
"""
from __future__ import annotations

import json
import math
import os
import warnings
import zipfile
from dataclasses import dataclass, field

import numpy as np

from ..files import atomic_open, atomic_path, atomic_write

META_PREFIX = "# meta: "
RAW_SUFFIX = ".f64"
SIDECAR_SUFFIX = ".json"
RAW_FORMAT = "deasense raw stream"


class ResultFileError(ValueError):
    """A result file that cannot be read (missing, truncated, not one of ours); one line."""


class ResultFileWarning(UserWarning):
    """A result file read with cells that are not numbers (counted), or an incomplete stream."""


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
        and the meta as a last comment line (read back by :meth:`load`); whole or not at all."""
        names = self.names
        data = np.column_stack([self.time] + [self.signals[n] for n in names])
        with atomic_open(path, "w") as f:
            np.savetxt(f, data, delimiter=",", header=",".join(["time"] + names), comments="",
                       fmt="%.17g")
            f.write(META_PREFIX + json.dumps(self.meta) + "\n")

    def save_npz(self, path) -> None:
        """Write ``path`` as a compressed NPZ (arrays ``time`` and ``signal:<name>``, ``meta``);
        whole or not at all."""
        with atomic_open(path, "wb") as f:
            np.savez_compressed(f, time=self.time, meta=json.dumps(self.meta),
                                **{f"signal:{n}": v for n, v in self.signals.items()})

    @classmethod
    def load(cls, path) -> "Result":
        """A result saved by :meth:`save_csv`, :meth:`save_npz` or streamed by a master.

        ``path`` ends in .csv, .npz or .f64 (a raw stream; its sidecar ``.f64.json`` may be
        given too).  A streamed .npz whose run was killed before it was closed is read from
        the raw stream it left (``<path>.f64``).  An incomplete stream loads with
        ``meta["complete"] = False`` and ``meta["time_reached"]``, and a
        :class:`ResultFileWarning`.

        Raises
        ------
        ResultFileError
            the file is missing, empty, truncated, malformed or not a result (one line).
        """
        path = os.fspath(path)
        if path.endswith(RAW_SUFFIX + SIDECAR_SUFFIX):
            path = path[:-len(SIDECAR_SUFFIX)]
        if path.endswith(".csv"):
            return _load_csv(cls, path)
        if path.endswith(RAW_SUFFIX):
            return _load_raw(cls, path)
        if not path.endswith(".npz"):
            raise ResultFileError(f"{path}: not a result file (expected .npz, .csv or "
                                  f"{RAW_SUFFIX})")
        if not os.path.exists(path) and os.path.exists(path + RAW_SUFFIX + SIDECAR_SUFFIX):
            return _load_raw(cls, path + RAW_SUFFIX)   # a streamed .npz killed before closing
        return _load_npz(cls, path)


def _one_line(exc) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _load_npz(cls, path):
    if not os.path.isfile(path):
        raise ResultFileError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise ValueError("a single .npy array, not an .npz archive")
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
            if not isinstance(meta, dict):
                raise ValueError("its meta is not a JSON object")
            if "names" in z.files:                       # streamed
                names = json.loads(str(z["names"]))
                if not (isinstance(names, list) and names and names[0] == "time"):
                    raise ValueError("its names are not a list starting with 'time'")
                chunks = sorted(k for k in z.files if k.startswith("rows_"))
                data = (np.concatenate([np.asarray(z[k], dtype=float).reshape(-1, len(names))
                                        for k in chunks]) if chunks
                        else np.empty((0, len(names))))
                return cls(data[:, 0].copy(), {n: data[:, j].copy() for j, n in enumerate(names)
                                               if j > 0}, meta)
            if "time" not in z.files:
                raise ValueError("it holds no 'time' array")
            time = np.asarray(z["time"], dtype=float)
            signals = {}
            for k in z.files:
                if k.startswith("signal:"):
                    v = np.asarray(z[k], dtype=float)
                    if v.shape != time.shape:
                        raise ValueError(f"signal {k[7:]!r} has {v.size} values, time {time.size}")
                    signals[k[len("signal:"):]] = v
            return cls(time, signals, meta)
    except ResultFileError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError, KeyError,
            TypeError, UnicodeDecodeError) as exc:
        raise ResultFileError(f"{path}: not a readable result .npz (truncated, corrupt or not "
                              f"written by deasense): {_one_line(exc)}") from None


def _load_raw(cls, path):
    sidecar = path + SIDECAR_SUFFIX
    try:
        with open(sidecar, "rb") as f:
            head = json.loads(f.read(64 * 2**20).decode("utf-8"))
        names = head["names"]
        width = int(head["width"])
        if head.get("format") != RAW_FORMAT or head.get("dtype") != "<f8" or \
                not isinstance(names, list) or len(names) != width or names[:1] != ["time"]:
            raise ValueError("not the sidecar of a deasense raw stream")
        meta = head.get("meta") or {}
        if not isinstance(meta, dict):
            raise ValueError("its meta is not a JSON object")
    except FileNotFoundError:
        raise ResultFileError(f"{path}: no raw stream here (its sidecar {sidecar} is missing)") \
            from None
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise ResultFileError(f"{sidecar}: not a readable stream header: {_one_line(exc)}") \
            from None
    try:
        size = os.path.getsize(path)
        rows = size // (8 * width)           # a row cut by a kill is dropped
        data = np.fromfile(path, dtype="<f8", count=rows * width).reshape(rows, width)
    except (OSError, ValueError) as exc:
        raise ResultFileError(f"{path}: the raw stream cannot be read: {_one_line(exc)}") from None
    meta = dict(meta)
    complete = bool(head.get("complete"))
    meta["complete"] = complete
    meta["time_reached"] = float(data[-1, 0]) if rows else None
    meta.setdefault("stream", {})
    meta["stream"] = dict(meta["stream"], path=path, rows=rows)
    if not complete:
        warnings.warn(f"{path}: an incomplete stream (its run did not close it: killed?): "
                      f"{rows} rows" + (f" up to t = {data[-1, 0]:.9g} s" if rows else ""),
                      ResultFileWarning, stacklevel=3)
    return cls(data[:, 0].copy(), {n: data[:, j].copy() for j, n in enumerate(names) if j > 0},
               meta)


def _load_csv(cls, path):
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise ResultFileError(f"{path}: cannot be read: {_one_line(exc)}") from None
    with f:
        first = f.readline(1 << 20)
        body = f.read()
    try:
        header = first.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise ResultFileError(f"{path}: not a result CSV (not text)") from None
    if not header:
        raise ResultFileError(f"{path}: empty (no header line 'time,<names>')")
    # fmpy's CSVs quote their names ("time","plant.d")
    names = [n.strip().strip('"') for n in header.split(",")]
    if names[0] != "time" or len(names) < 2 or any(not n for n in names) or \
            len(set(names)) != len(names):
        raise ResultFileError(f"{path}: the first line is not a header 'time,<names>' (got "
                              f"{header[:60]!r})")
    width = len(names)
    meta = {}
    lines = body.split(b"\n")
    cut = None
    if lines and lines[-1] == b"":
        lines.pop()
    elif lines:
        cut = lines.pop()                    # the last line has no newline: cut by a kill
    if lines and lines[-1].startswith(META_PREFIX.encode()):
        raw_meta = lines.pop()[len(META_PREFIX):]
        try:
            meta = json.loads(raw_meta.decode("utf-8"))
            if not isinstance(meta, dict):
                raise ValueError("not an object")
        except (ValueError, UnicodeDecodeError) as exc:
            warnings.warn(f"{path}: its '# meta:' line is not readable JSON ({_one_line(exc)}); "
                          "loaded without meta", ResultFileWarning, stacklevel=3)
            meta = {}
    text = [ln.decode("utf-8", "replace") for ln in lines]
    data = None
    try:                                     # the fast path: a well-formed file
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = np.loadtxt(text, delimiter=",", comments="#", ndmin=2, dtype=float)
        if data.size and data.shape[1] != width:
            data = None
    except ValueError:
        data = None
    bad, first_bad = 0, None
    if data is None:                          # find what is wrong, line by line
        rows = []
        for number, line in enumerate(text, start=2):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            cells = line.split(",")
            if len(cells) != width:
                raise ResultFileError(f"{path}: line {number} has {len(cells)} cells, the "
                                      f"header {width} ({header[:40]})")
            row = []
            for col, cell in enumerate(cells):
                try:
                    v = float(cell)
                except ValueError:
                    v = math.nan
                if v != v:
                    bad += 1
                    if first_bad is None:
                        first_bad = (number, names[col], cell.strip()[:20])
                row.append(v)
            rows.append(row)
        data = np.array(rows, dtype=float).reshape(-1, width)
    elif np.isnan(data).any():
        nan = np.isnan(data)
        bad = int(nan.sum())
        r, c = np.argwhere(nan)[0]
        first_bad = (int(r) + 2, names[c], "nan")
    if cut is not None and cut.strip():
        warnings.warn(f"{path}: its last line is incomplete (a run killed while writing?): "
                      "dropped", ResultFileWarning, stacklevel=3)
        meta = dict(meta, complete=False)
    if not data.size:
        raise ResultFileError(f"{path}: holds a header but no rows")
    if bad:
        line, col, cell = first_bad
        warnings.warn(f"{path}: {bad} cell(s) are not numbers (NaN or non-numeric), read as NaN; "
                      f"the first at line {line}, column {col}: {cell!r}", ResultFileWarning,
                      stacklevel=3)
    return cls(data[:, 0].copy(), {n: data[:, j].copy() for j, n in enumerate(names) if j > 0},
               meta)


class RawStream:
    """Rows appended to ``<path>`` (float64, C order) beside the sidecar ``<path>.json``.

    The sidecar is written whole before the first row (``complete: false``) and again by
    ``close``; between them every :meth:`write` goes straight to the operating system,
    so a kill of the process loses nothing already written.  The data file is locked
    (``flock``) while it is written: a second writer of the same path is refused.
    """

    def __init__(self, path, names, meta=None):
        from ..files import FolderInUse, file_mode, lock_file
        self.path = os.fspath(path)
        self.names = list(names)
        self.width = len(self.names)
        self.rows = 0
        self.last_time = None
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_BINARY", 0), file_mode())
        if not lock_file(fd):
            os.close(fd)
            raise FolderInUse(16, f"{self.path} is being written by another run: choose another "
                                  "file")
        os.ftruncate(fd, 0)
        self._f = open(fd, "wb", buffering=0)
        self._head(meta or {}, False)

    def _head(self, meta, complete) -> None:
        head = {"format": RAW_FORMAT, "version": 1, "dtype": "<f8", "order": "C",
                "names": self.names, "width": self.width, "complete": complete,
                "rows": self.rows, "time_reached": self.last_time, "meta": meta}
        atomic_write(self.path + SIDECAR_SUFFIX, json.dumps(head, allow_nan=True) + "\n")

    def write(self, rows: np.ndarray) -> None:
        rows = np.ascontiguousarray(rows, dtype="<f8")
        if rows.size:
            self._f.write(rows.tobytes())
            self.rows += rows.shape[0]
            self.last_time = float(rows[-1, 0])

    def close(self, meta: dict | None, complete: bool) -> None:
        if self._f is not None:
            self._f.close()                  # releases the lock
            self._f = None
            if meta is not None:
                self._head(meta, complete)


def raw_to_npz(raw: str, target: str, chunk_rows: int = 10000) -> None:
    """Turn a closed raw stream into the streamed .npz layout, chunk by chunk, whole or not at
    all; then remove the raw stream."""
    head = json.loads(open(raw + SIDECAR_SUFFIX, "rb").read())
    width = head["width"]
    with atomic_path(target) as tmp, zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED,
                                                     allowZip64=True) as z:
        def put(name, array):
            with z.open(name + ".npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asarray(array), allow_pickle=False)

        put("names", json.dumps(head["names"]))
        rows = os.path.getsize(raw) // (8 * width)
        with open(raw, "rb") as f:
            for k, first in enumerate(range(0, rows, chunk_rows)):
                count = min(chunk_rows, rows - first)
                put(f"rows_{k:06d}", np.fromfile(f, dtype="<f8", count=count * width)
                    .reshape(count, width))
        put("meta", json.dumps(head["meta"]))
    _unlink(raw, raw + SIDECAR_SUFFIX)


class RowWriter:
    """Append rows to a .csv, a raw stream (.f64) or a streamed .npz during a run (see the
    module docstring); ``flush`` hands what was written to the operating system."""

    def __init__(self, path, names, meta=None):
        from ..files import FolderInUse, file_mode, lock_file
        self.path = os.fspath(path)
        self.names = list(names)
        self._csv = self._raw = None
        if not self.path.endswith((".csv", ".npz", RAW_SUFFIX)):
            raise ValueError(f"stream_to {self.path!r}: the file must end in .npz, .csv or "
                             f"{RAW_SUFFIX}")
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        if self.path.endswith(".csv"):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, file_mode())
            if not lock_file(fd):
                os.close(fd)
                raise FolderInUse(16, f"{self.path} is being written by another run: choose "
                                      "another file")
            os.ftruncate(fd, 0)
            self._csv = open(fd, "w")
            self._csv.write(",".join(self.names) + "\n")
        else:
            raw = self.path if self.path.endswith(RAW_SUFFIX) else self.path + RAW_SUFFIX
            self._raw = RawStream(raw, self.names, meta)
            if raw != self.path:
                # an older x.npz must not be read as this run's after a kill
                try:
                    os.unlink(self.path)
                except FileNotFoundError:
                    pass

    def write(self, rows: np.ndarray) -> None:
        """Append rows (2-D, one column per name)."""
        if self._csv is not None:
            np.savetxt(self._csv, rows, delimiter=",", fmt="%.17g")
        else:
            self._raw.write(rows)

    def flush(self) -> None:
        if self._csv is not None:
            self._csv.flush()

    def close(self, meta: dict | None, complete: bool = True) -> None:
        """Write ``meta`` and close the file; ``meta`` None (a run that failed to set up)
        removes the file instead."""
        if self._csv is not None:
            if meta is not None:
                self._csv.write(META_PREFIX + json.dumps(meta) + "\n")
            self._csv.close()
            self._csv = None
            if meta is None:
                _unlink(self.path)
        elif self._raw is not None:
            raw = self._raw
            raw.close(meta, complete)
            self._raw = None
            if meta is None:
                _unlink(raw.path, raw.path + SIDECAR_SUFFIX)
            elif raw.path != self.path:
                raw_to_npz(raw.path, self.path)


def _unlink(*paths) -> None:
    for p in paths:
        try:
            os.unlink(p)
        except OSError:
            pass
