"""Reference implementations of slipd's equations, for differential tests and
as the performance baseline: the controller in plain NumPy
(controller_ref), the state estimator (estimator_ref), the traction estimator
(traction_ref) and the reference governor (governor_ref) in plain Python; the
C++ core ports each of them. Not part of the runtime package."""
