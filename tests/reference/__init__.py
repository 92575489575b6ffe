"""Plain NumPy references of slipd's equations, for differential tests and as
the performance baseline. Not part of the runtime package."""
