"""Learned sensor models in one place: :class:`~octofuse.sensors.noise.NoiseModel` (what sensors and
inserts take), the maximum-likelihood fits and training pairs
(:mod:`octofuse.eval.sensor_models`), the grids from point posteriors and the model-weighted
fusion (:mod:`octofuse.eval.point_grids`), and the source's experiment
(:mod:`octofuse.eval.learned_fusion`). See docs/sensor_models.md.
"""

from octofuse.eval.learned_fusion import (SOURCE_RATIOS, SOURCE_TABLE_I,
                                          run_sensor_model_experiment)
from octofuse.eval.point_grids import fuse_points, posterior_grid, ray_axis_sigma
from octofuse.eval.sensor_models import (Samples, fit_both, fit_learned, fit_rigid,
                                         laser_line_samples, likelihood_ratio, sigma_recovery,
                                         simulated_camera_samples, simulated_laser_samples,
                                         tum_samples)
from octofuse.sensors.noise import INPUTS, NoiseModel

__all__ = ["NoiseModel", "INPUTS", "Samples", "fit_rigid", "fit_learned", "fit_both",
           "likelihood_ratio", "sigma_recovery", "simulated_camera_samples",
           "simulated_laser_samples", "tum_samples", "laser_line_samples", "posterior_grid",
           "ray_axis_sigma", "fuse_points", "run_sensor_model_experiment", "SOURCE_TABLE_I",
           "SOURCE_RATIOS"]
