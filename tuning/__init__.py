"""Gradient-based tuning of the FAS controller's eigenvalues and eps (see ``fasjax tune``)."""
