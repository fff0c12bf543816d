"""exorehab control layer: controllers, error transforms, RBF, references, metrics.

Imports only ``plant``'s types and models, never ``app``.
"""
