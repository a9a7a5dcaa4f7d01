"""Measured-like signals for the estimator's wrapper stages (the viscoelastic-aware map, the
drift tracker, the stroke observer): an actuation ramp from 300 to 1200 V over 0.2 s with the
100 V, 1 kHz sensing sine on top, and a current of the injection's size growing with it.  Not
a physical RC (tests/rc_reference.py is): enough to drive every stage through its start-up
and a change, with the state round trips and the refusals exercised."""
import numpy as np

TS = 50e-6


def ramp_signals(n=6000):
    """(v, i) sampled at TS: n samples."""
    t = np.arange(n) * TS
    ramp = np.clip(t / 0.2, 0.0, 1.0)
    v = 300.0 + 900.0 * ramp + 100.0 * np.sin(2 * np.pi * 1000.0 * t)
    i = 6e-5 * np.cos(2 * np.pi * 1000.0 * t) * (1.0 + 0.2 * ramp)
    return v, i
