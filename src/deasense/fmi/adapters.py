"""The three FMU classes: each is its core plus the generic adapter, nothing more."""
from ..amplifier import AmplifierCore
from ..estimator import SelfSensingEstimatorCore
from ..plant import DEAPlantCore
from .base import CoreAdapter
from .descriptions import DESCRIPTIONS, STOP_TIME


class DEAPlantAdapter(CoreAdapter):
    CORE = DEAPlantCore
    DESCRIPTION = DESCRIPTIONS["DEAPlant"]
    STOP_TIME = STOP_TIME


class AmplifierAdapter(CoreAdapter):
    CORE = AmplifierCore
    DESCRIPTION = DESCRIPTIONS["Amplifier"]
    STOP_TIME = STOP_TIME


class SelfSensingEstimatorAdapter(CoreAdapter):
    CORE = SelfSensingEstimatorCore
    DESCRIPTION = DESCRIPTIONS["SelfSensingEstimator"]
    STOP_TIME = STOP_TIME
