"""A protocol's configuration of the controller and of the simulated world.

:mod:`experiment.protocol` is the file format and stays light (the log and the analysis import it); the
controller's :class:`~experiment.control.controller.ControllerConfig` (with its sensor model, eq. (7)) and
the plant's :class:`~experiment.world.plant.PlantConfig` are built from it here, where both may be imported.
The keys map one to one (``[path] control_points`` → ``n_control``, ``[rates] control_hz`` → ``dt`` …);
everything is a pure function of the validated protocol.
"""

from __future__ import annotations

import math

import numpy as np

from experiment.control.controller import ControllerConfig
from experiment.control.sensor_model import SensorModel, marker_positions
from experiment.protocol import Protocol
from experiment.world.plant import PlantConfig


def sensor_model(protocol: Protocol) -> SensorModel:
    """The four markers at ``[world] marker_distance`` (eq. (7)), R = r I, the weight thresholds D1 < D2."""
    w = protocol.config.world
    return SensorModel(
        marker_positions(w.marker_distance), np.full(4, w.measurement_variance), w.weight_full_below,
        w.weight_zero_above,
    )


def controller_config(protocol: Protocol) -> ControllerConfig:
    """The shared controller's parameters: ``[path]``, ``[controller]``, the sensor model and the sensing rate."""
    c = protocol.config
    path, ctl, rates = c.path, c.controller, c.rates
    gains = ctl.model_dump(exclude={"user_leash"})
    return ControllerConfig(
        sensor=sensor_model(protocol),
        n_control=path.control_points,
        period=path.period_s,
        n_samples=path.samples,
        length_desired=path.length,
        user_task=path.user_task,
        point_ahead=path.point_ahead_s,
        measurement_rate=rates.control_hz / rates.measurement_every,
        measurement_variance_rate=c.world.measurement_variance_rate,
        user_leash=math.inf if ctl.user_leash is None else ctl.user_leash,  # left out: eq. (10) as written
        **gains,
    )


def plant_config(protocol: Protocol) -> PlantConfig:
    """The simulated world's rates, noise and initial conditions (``[rates]``, ``[world]``)."""
    w, rates = protocol.config.world, protocol.config.rates
    return PlantConfig(
        dt=protocol.dt,
        measurement_every=rates.measurement_every,
        actuation_noise_std=w.actuation_noise_std,
        actuation_noise_density=w.actuation_noise_density,
        q0_true=w.true_start,
        q0_estimate=w.estimated_start,
        P0_diag=w.initial_covariance_diag,
    )
