"""Science core: roll processes, instrument models, theory and estimators (no rclpy)."""

from .errors import InfiniteVarianceError, ParameterError, UnstableInstrumentError
from .instruments import (
                          MODELS,
                          Gyrocompass,
                          Gyropendulum,
                          Gyrostabilizer,
                          Gyrotachometer,
                          make_instrument,
)
from .roll import RollGenerator, RollProcess
from .theory import (
                          AugmentedSystem,
                          default_roll_for,
                          estimate_floor,
                          harmonic_response,
                          stationary_stats,
)

__all__ = ['InfiniteVarianceError', 'ParameterError', 'UnstableInstrumentError', 'MODELS',
           'Gyrocompass', 'Gyropendulum', 'Gyrostabilizer', 'Gyrotachometer',
           'make_instrument', 'RollGenerator', 'RollProcess', 'AugmentedSystem',
           'default_roll_for', 'estimate_floor', 'harmonic_response', 'stationary_stats']
