"""Excitation monitor of the estimator: is the regression informative enough to update?

Why.  The RLS (12) learns theta from the sensing injection.  Without it (the
injection switched off, the current channel dead, i = 0, or clipped at its
range) the data no longer determine theta: the plain form winds up, and even
the bounded form follows whatever the degenerate data suggest (measured before
this monitor: C_hat 114 times too large after 2 s of i = 0 at 300 V, with
status OK).  The monitor decides, once per sensing period, whether the period
just ended was *excited*; while it is not, the RLS does not update (nothing
winds up), and the estimates hold their last good values.

Measure (cheap: one multiply-add and two comparisons per sample in the kernel, the rest in
:func:`monitor_events`, called once per period and at the rare per-sample events).  Over each block of M = 1 / (T_s f_e) samples (one sensing period)
the estimator sums the energy of the filtered current regressor,
E = sum_k phi_i,k^2 with phi_i = R_SCALE F(z) i (volts, :mod:`.models`), the
regressor that carries the information about C.  Measurement noise alone, white
with RMS ``i_noise``, gives the mean

    E_noise = M (R_SCALE i_noise)^2 b / (2 - b),      b = 1 - exp(-T_s / tau_f)

(b / (2 - b) is the noise-power gain of the first-order prefilter (24)-(26);
1 without prefilter).  A period is excited when

    E > excite_snr^2 E_noise        (the injection stands out of the noise by
                                     ``excite_snr`` in RMS; default 10 = 20 dB)

and its current shows no clipped stretch: ``clip_run`` consecutive samples of
bit-identical current (default 5; armed after the first excited period, because a run
starts from an uncharged DEA whose first measured currents are exactly 0).  A saturated
channel outputs a constant code (flat tops: a 48 uA injection clipped at 30 uA is flat for
5-6 samples per crest), whereas a live current repeats a code only by chance: where the
signal itself is still (the crests of a slow injection, e.g. 200 Hz) two samples share a
6.1 nA code of the 16-bit +-200 uA range with probability p ~ q / (sqrt(2) sigma sqrt(2 pi))
~ 0.009 under 0.2 uA RMS noise.  Three equal samples (p^2 per sample) then happen about once
a second at 20 kHz (seen on the 200 Hz sensing bench with the first default of 3: a false
hold); five (p^4 ~ 7e-9 per sample) about once in hours at 200 Hz and practically never at
1 kHz, where the injection moves i by >= 2.3 uA per sample.  A current of exactly 0 is held
after ``ZERO_REPEATS`` + 1 = 3 samples already (a dead channel or an open circuit: a live
current passes 0 where it moves fastest, so a repeated 0 code is not a chance event).  Measured at the defaults
(100 V at 1 kHz into the DEA): E ~ 7e3 V^2 per period against a threshold of
7.9 V^2, so normal operation is 30 dB clear of it and never held.

Hold and revert.  The decision comes at the end of a period, and the prefilter
carries a loss into the next period's energy, so the verdict "not excited" can
come up to two periods after the loss, while the RLS has already been fed the
degenerate samples.  The monitor therefore keeps the estimator's state at the
end of its last ``DEPTH`` = 3 excited periods (theta, P, C and the published
outputs; copied once per period) and, on a loss, reverts to the oldest of them:
a state that had seen only excited data.  C_hat then holds the value it had
about one to two periods before the loss (the "last good value"); between the
loss and the verdict it follows the RLS, which is how far it strays in the first
milliseconds (tests/fmu/test_estimator_gap.py measures it).  When a period is
excited again the RLS resumes from the held state with its held covariance (no
wind-up, so no burst) and the post filter restarts at rest at the held C_hat.

Both tests switch off with ``excite_snr`` = 0 and ``clip_run`` = 0 (the paper's
estimator: every sample updates).  Messages (``core.messages``, forwarded to
the FMU log): a warning when excitation is lost (with the reason and the held
value) and one when it returns.

Standard library only: this module runs inside the estimator FMU.
"""
from __future__ import annotations

#: Number of excited periods whose end state is kept; a loss reverts to the oldest.
DEPTH = 3

#: Repeats of an exactly-0 current (after the first sample) that mark a dead channel at once.
ZERO_REPEATS = 2

#: Consecutive bit-identical current samples above which ``clip_run`` disables the clip test.
NO_CLIP = 1 << 62


def noise_energy(M: int, b: float, i_noise: float, r_scale: float) -> float:
    """E_noise [V^2]: mean energy of M filtered, scaled samples of white current noise."""
    return M * (r_scale * i_noise) ** 2 * b / (2.0 - b)


def outputs(core) -> tuple:
    """The published outputs a hold keeps: C_hat, C_raw, Rs_hat, Rl_hat, d_hat."""
    return (core.C_hat, core.C_raw, core.Rs_hat, core.Rl_hat, core.d_hat)


def monitor_events(core, c: dict, p: dict, M: int, state, restore, rest):
    """The excitation monitor as a kernel runs it: one helper for the three kernels.

    The kernel keeps the per-sample sums in its own closure cells (the sample index in the
    period ``jp``, the energy ``ee``, the last current ``il``, the verdict ``ex``): per
    sample it increments jp and, unless jp reached the next event index ``jq`` or the
    current i repeats il, adds x^2 to ee, x its filtered current regressor; otherwise it
    calls ``ex, jp, ee, jq = event(t, i, il, jp, ee, x, ex)``, which adds x^2 itself and
    handles what is rare: the end of a sensing period (``jp`` = M + 1: the verdict of
    :meth:`ExcitationMonitor.judge`, which may revert the kernel to its last good state),
    the half-period energy test (``excite_drop``; ``jq`` is the next sample index that needs
    it) and a repeated current (``clip_run`` bit-identical samples, or ``ZERO_REPEATS`` + 1
    samples of exactly 0 A, mark a clipped or dead channel; the run is counted across
    periods).

    Parameters
    ----------
    core : object
        the estimator core: its outputs are held and published, its log gets the warnings.
    c : dict
        the kernel constants (:func:`.kernel_common.constants`): ``e_min``, ``nclip``.
    p : dict
        the resolved parameters (``excite_drop``).
    M : int
        samples per sensing period.
    state : callable
        ``state()`` -> the kernel's tuple (theta, P, C) now.
    restore : callable
        ``restore(tuple)`` sets the kernel's theta, P, C from such a tuple.
    rest : callable
        ``rest(x)``: the post filter at rest at x (when the excitation returns).

    Returns
    -------
    event, get, check, put, start
        ``event`` as above; ``get(jp, ee, il, ex)`` the monitor's part of the kernel state;
        ``check(st, n)`` validates such a part of a kernel with n state floats (and loads
        the monitor's own state); ``put(checked)`` -> (jp, ee, il, ex, jq) for the kernel;
        ``start`` the initial ``jq``.
    """
    mon = ExcitationMonitor(core, c["e_min"], p["excite_drop"], state() + (outputs(core),))
    judge, lose, lose_drop = mon.judge, mon.lose, mon.lose_drop
    nclip = c["nclip"]
    half = M // 2 if M >= 4 else 0
    flat = 0                       # 1 once a clipped stretch was seen in this period
    ifl = 0.0                      # current of that stretch [A]
    nf = 0                         # consecutive repeats of a current so far
    g_last = -2                    # sample number (base + jp) of the last repeat
    base = 0                       # sample number of the current period's start
    edrop = -1.0                   # half-period energy below which it is lost at once
    ncl = NO_CLIP                  # clip test armed after the first excited period
    end = M + 1                    # jp of the sample after a period's end: the verdict

    def hold(back):
        restore(back[:-1])
        core.C_hat, core.C_raw, core.Rs_hat, core.Rl_hat, core.d_hat = back[-1]
        core.excited = 0.0

    def next_event(jp, ex):
        return half if half and jp < half and edrop > 0.0 and ex else end

    def event(t, i, il, jp, ee, x, ex):
        nonlocal flat, ifl, nf, g_last, base, edrop, ncl
        if jp > M:                 # a sensing period since the last verdict
            back = judge(t, ee, flat, ifl, state() + ((core.C_hat, core.C_raw, core.Rs_hat,
                                                       core.Rl_hat, core.d_hat),))
            flat = 0
            base += M
            if back is not None:   # lost: back to the last good state, held
                hold(back)
            elif mon.excited != ex:
                rest(core.C_hat)   # back: the post filter restarts at rest at the held C_hat
                core.excited = 1.0
            ex = mon.excited
            edrop = mon.e_drop
            ncl = nclip if mon.armed else NO_CLIP
            jp = 1
            ee = 0.0
        ee += x * x
        if jp == half and ee < edrop and ex:     # the energy collapsed within the period
            hold(lose_drop(t, ee))
            ex = 0
        if i == il:                # a run of identical currents: clipped or a dead channel?
            g = base + jp
            nf = nf + 1 if g == g_last + 1 else 1
            g_last = g
            if nf >= ncl or (nf >= ZERO_REPEATS and i == 0.0 and ncl < NO_CLIP):
                flat = 1
                ifl = i
                if ex:             # hold at once, not at the period end
                    hold(lose(t, f"the current is flat at i = {i:.6g} A for {nf + 1} "
                                 f"samples (clipped at the sensor's range or a dead channel)"))
                    ex = 0
        # the next event index (next_event, inlined: this runs twice per period)
        return ex, jp, ee, (half if half and jp < half and edrop > 0.0 and ex else end)

    def get(jp, ee, il, ex):
        run = nf if g_last == base + jp else 0
        return {"period_sample": jp, "energy": ee, "flat": flat, "i_flat": ifl, "run": run,
                "i_last": il, "excited": ex, "monitor": mon.get_state()}

    def check(st, n):
        mon.set_state(st["monitor"], n)
        return (int(st["period_sample"]), float(st["energy"]), int(st["flat"]),
                float(st["i_flat"]), int(st["run"]), float(st["i_last"]), int(st["excited"]))

    def put(checked):
        nonlocal flat, ifl, nf, g_last, base, edrop, ncl
        jp, ee, flat, ifl, nf, il, ex = checked
        base = 0
        g_last = jp if nf > 0 else -2
        edrop = mon.e_drop
        ncl = nclip if mon.armed else NO_CLIP
        return jp, ee, il, ex, next_event(jp, ex)

    return event, get, check, put, next_event(0, 1)


class ExcitationMonitor:
    """The once-per-period part of the monitor (:func:`monitor_events` drives it).

    Parameters
    ----------
    core : object
        the estimator core, whose ``messages`` list receives the warnings.
    e_min : float
        energy threshold [V^2] over one period (``excite_snr^2 E_noise``); -1 disables it.
    drop : float
        ``excite_drop``: a half period whose energy is below ``drop`` times the smaller of
        the last two periods' loses the excitation at once (0 disables).
    snapshot : tuple
        the kernel's state at initialization (the first "last good" state).

    Attributes
    ----------
    excited : int
        1 while the RLS updates, 0 while the estimates are held.
    snaps : list of tuple
        end states of the last DEPTH excited periods, oldest at index ``k``.
    e_last : tuple of float
        energies of the last two periods (0 until there are two).
    e_drop : float
        the half-period threshold in force (-1: none).
    t_lost : float
        time [s] of the last loss (for the message at the return).
    """

    def __init__(self, core, e_min: float, drop: float, snapshot: tuple):
        self.core = core
        self.e_min = e_min
        self.drop = drop
        self.excited = 1
        self.snaps = [snapshot] * DEPTH
        self.k = 0
        self.e_last = (0.0, 0.0)
        self.e_drop = -1.0
        self.t_lost = 0.0
        self.partial = 0
        self.armed = 0       # 1 after the first excited period: the clip test then applies

    def judge(self, t: float, energy: float, flat: int, i_flat: float, snapshot: tuple):
        """Verdict on the period that ended at ``t``: returns the state to revert to, or None.

        ``energy``: its E; ``flat``: 1 if a clipped stretch was seen (at current ``i_flat``);
        ``snapshot``: the kernel's state now.  Updates :attr:`excited` and :attr:`e_drop`.
        """
        good = energy > self.e_min and not flat and not self.partial
        self.partial = 0
        self.e_last = (self.e_last[1], energy)
        ref = min(self.e_last)
        self.e_drop = 0.5 * self.drop * ref if self.drop > 0.0 and ref > 0.0 else -1.0
        if self.excited:
            if good:
                self.armed = 1
                self.snaps[self.k] = snapshot
                self.k = (self.k + 1) % DEPTH
                return None
            if flat:
                return self.lose(t, partial=0, why=f"the current is flat at i = {i_flat:.6g} A "
                                                   f"(clipped at the sensor's range or a dead channel)")
            return self.lose(t, partial=0, why=f"the current regressor's energy over the last "
                             f"sensing period, {energy:.3g} V^2, is not above the threshold "
                             f"{self.e_min:.3g} V^2 (excite_snr^2 times the noise energy of i_noise)")
        if good:
            self.excited = 1
            self.core._log("warning", f"excitation back at t = {t:.9g} s after "
                                      f"{t - self.t_lost:.6g} s; the estimates update again")
        return None

    def lose(self, t: float, why: str, partial: int = 1):
        """Excitation lost at ``t`` (mid-period or at its end): the state to revert to.

        ``partial``: lost within a period, whose energy then still holds excited samples,
        so its end does not count as a return.
        """
        old = self.snaps[self.k]
        self.snaps = [old] * DEPTH
        self.k = 0
        self.excited = 0
        self.t_lost = t
        self.partial = partial
        self.core._log("warning", f"excitation lost at t = {t:.9g} s: {why}; C_hat, d_hat and the "
                                  f"RLS held at their last good values (C_hat = {old[-1][0]:.6g} F) "
                                  f"until it returns")
        return old

    def lose_drop(self, t: float, energy: float):
        return self.lose(t, f"the current regressor's energy over half a sensing period, "
                            f"{energy:.3g} V^2, dropped below excite_drop = {self.drop:g} times "
                            f"that of the last periods")

    def get_state(self) -> dict:
        return {"excited": self.excited, "snaps": [list(s[:-1]) + [list(s[-1])] for s in self.snaps],
                "k": self.k, "t_lost": self.t_lost, "e_last": list(self.e_last),
                "e_drop": self.e_drop, "partial": self.partial, "armed": self.armed}

    def set_state(self, st: dict, n: int) -> None:
        snaps = []
        for s in st["snaps"]:
            if len(s) != n + 1 or len(s[-1]) != 5:
                raise ValueError(f"excitation snapshot of {len(s)} entries, expected {n + 1}")
            snaps.append(tuple(float(x) for x in s[:-1]) + (tuple(float(x) for x in s[-1]),))
        if len(snaps) != DEPTH:
            raise ValueError(f"{len(snaps)} excitation snapshots, expected {DEPTH}")
        excited, k = int(st["excited"]), int(st["k"])
        if excited not in (0, 1) or not 0 <= k < DEPTH:
            raise ValueError(f"excitation state excited = {excited}, k = {k} out of range")
        e_last = tuple(float(x) for x in st["e_last"])
        if len(e_last) != 2:
            raise ValueError("excitation state e_last must have 2 entries")
        self.snaps, self.k, self.excited, self.t_lost = snaps, k, excited, float(st["t_lost"])
        self.e_last, self.e_drop, self.partial = e_last, float(st["e_drop"]), int(st["partial"])
        self.armed = int(st["armed"])
