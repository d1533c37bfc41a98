"""The application layer: config files, the ``pdtilc`` CLI, the paper's experiment, reports, figures, Meshcat.

It imports the core (``pdtilc_pin.*``) and is never imported by it.
"""
