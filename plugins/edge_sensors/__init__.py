"""The ``edge_sensors`` observation: the paper's image pipeline and its energy term."""

from bayesmotion.plugins.edge_sensors.observation import (
                                                          EdgeSensorsConfig,
                                                          EdgeSensorsObservation,
                                                          bayesmotion_plugins,
)

__all__ = ["EdgeSensorsConfig", "EdgeSensorsObservation", "bayesmotion_plugins"]
