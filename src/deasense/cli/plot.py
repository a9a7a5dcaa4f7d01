"""``deasense plot``: signals of a recorded CSV (``fmpy simulate --output-file``, ``--csv``) or
``.npz`` over time, into a PNG with the units of the model descriptions."""
from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

from ..analysis.plots import signals_figure
from ..cosim.results import Result, ResultFileWarning
from ..files import atomic_path
from .overrides import UsageError


def add_parser(sub):
    """Register ``deasense plot``."""
    p = sub.add_parser("plot", help="plot signals of a CSV (fmpy simulate --output-file, --csv) or "
                                    ".npz over time into a PNG")
    p.add_argument("file")
    p.add_argument("names", nargs="*", help="signals to plot (default: the first 8); 'd' matches 'plant.d'")
    p.add_argument("--out", help="PNG to write (default: the file with .png)")
    p.set_defaults(func=cmd_plot)
    return p


def load_table(path: Path):
    """(time, {name: values}) of an fmpy CSV, a deasense CSV, NPZ or raw stream; a bad file
    is a one-line :class:`~deasense.cosim.results.ResultFileError`, NaN and non-numeric cells
    one warning line each on stderr (their count and the first of them)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResultFileWarning)
        r = Result.load(path)
    for w in caught:
        if issubclass(w.category, ResultFileWarning):
            print(f"deasense plot: warning: {w.message}", file=sys.stderr)
    if len(r.time) == 0:
        raise UsageError(f"{path} holds no rows to plot")
    return np.asarray(r.time, dtype=float), dict(r.signals)


def cmd_plot(args):
    """Plot the chosen signals of a recorded file."""
    path = Path(args.file)
    if not path.is_file():
        raise UsageError(f"{path} does not exist")
    t, cols = load_table(path)
    chosen = []
    for want in args.names or list(cols)[:8]:
        match = [n for n in cols if n == want] or [n for n in cols if n.split(".")[-1] == want]
        if not match:
            raise UsageError(f"{path} has no signal {want!r} (signals: {', '.join(cols)})")
        chosen += [m for m in match if m not in chosen]
    out = Path(args.out) if args.out else path.with_suffix(".png")
    fig = signals_figure(t, {n: cols[n] for n in chosen}, title=path.name)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    more = (f" (the first 8 of {len(cols)} signals; name the ones you want)"
            if not args.names and len(cols) > 8 else "")
    print(f"wrote {out}: {', '.join(chosen)} over {t[0]:g}-{t[-1]:g} s{more}")
    return 0
