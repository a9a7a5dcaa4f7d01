"""What the FMI 2 and FMI 3 builds of each FMU say about themselves (no pythonfmu import here:
both adapter sets use it, and each FMU embeds only its own pythonfmu)."""

DESCRIPTIONS = {
    "DEAPlant": ("Circular out-of-plane dielectric elastomer actuator biased by a negative-rate "
                 "bistable spring and a linear spring: membrane electro-mechanics and the RC "
                 "circuit of eq. (3) with C(d), Rs(d), Rl(d) (Rizzello et al., Sec. II)."),
    "Amplifier": ("High-voltage amplifier with sensing injection (Trek 610E-like limits) and the "
                  "voltage/current measurement chain: noise, anti-alias filter, ADC quantization."),
    "SelfSensingEstimator": ("Self-sensing estimator of Rizzello et al., Sec. III: RLS on the DEA "
                             "electrical model, prefilter F(z), comb/notch post filter and the "
                             "C -> d calibration polynomial."),
}

#: DefaultExperiment stop time: 1000 steps of 50 us, so that `fmpy simulate` keeps the 50 us
#: step (it widens the output interval until a run has at most 1000 steps).
STOP_TIME = 0.05
