"""The three FMU classes: each is its core plus the generic adapter, nothing more."""
from ..amplifier import AmplifierCore
from ..estimator import SelfSensingEstimatorCore
from ..plant import DEAPlantCore
from .base import CoreAdapter


class DEAPlantAdapter(CoreAdapter):
    CORE = DEAPlantCore
    DESCRIPTION = ("Circular out-of-plane dielectric elastomer actuator biased by a negative-rate "
                   "bistable spring and a linear spring: membrane electro-mechanics and the RC "
                   "circuit of eq. (3) with C(d), Rs(d), Rl(d) (Rizzello et al., Sec. II).")
    STOP_TIME = 0.05


class AmplifierAdapter(CoreAdapter):
    CORE = AmplifierCore
    DESCRIPTION = ("High-voltage amplifier with sensing injection (Trek 610E-like limits) and the "
                   "voltage/current measurement chain: noise, anti-alias filter, ADC quantization.")
    STOP_TIME = 0.05


class SelfSensingEstimatorAdapter(CoreAdapter):
    CORE = SelfSensingEstimatorCore
    DESCRIPTION = ("Self-sensing estimator of Rizzello et al., Sec. III: RLS on the DEA electrical "
                   "model, prefilter F(z), comb/notch post filter and the C -> d calibration polynomial.")
    STOP_TIME = 0.05
