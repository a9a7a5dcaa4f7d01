"""The three FMI 3.0 FMU classes: each is its core plus the generic adapter, nothing more."""
from ..amplifier import AmplifierCore
from ..estimator import SelfSensingEstimatorCore
from ..fmi.descriptions import DESCRIPTIONS, STOP_TIME
from ..plant import DEAPlantCore
from .base import CoreAdapter3


class DEAPlantAdapter3(CoreAdapter3):
    CORE = DEAPlantCore
    DESCRIPTION = DESCRIPTIONS["DEAPlant"]
    STOP_TIME = STOP_TIME


class AmplifierAdapter3(CoreAdapter3):
    CORE = AmplifierCore
    DESCRIPTION = DESCRIPTIONS["Amplifier"]
    STOP_TIME = STOP_TIME


class SelfSensingEstimatorAdapter3(CoreAdapter3):
    CORE = SelfSensingEstimatorCore
    DESCRIPTION = DESCRIPTIONS["SelfSensingEstimator"]
    STOP_TIME = STOP_TIME
