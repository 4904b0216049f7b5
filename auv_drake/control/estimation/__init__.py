"""Estimation (paper Fig. 2, the measurement path): the ocean-current EKF.

- :mod:`.current_estimator`: :class:`~.current_estimator.CurrentEstimator`, the earth-frame current,
  force bias and hydrodynamic scale from the measured state and the applied actuation, composed of
  :mod:`.filter_model` (the state layout, the kinetic model, its Jacobian and the predictor) and
  :mod:`.filter_corrector` (the velocity and water-track measurement models, the Joseph-form update);
- :mod:`.estimator_config`: :class:`~.estimator_config.EstimatorConfig`, its parameters (the
  scenario's ``estimator`` section);
- :mod:`.current_bound`: :func:`~.current_bound.bounded_current`, the estimate handed to the
  controllers, projected onto the currents the design covers.

May import :mod:`auv_drake.model`, :mod:`auv_drake.control.config` and
:mod:`auv_drake.control.memory`; not the other control folders, the synthesis or
:mod:`auv_drake.systems`. Re-exports nothing.
"""
