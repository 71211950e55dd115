"""Inference layer: priors, likelihood blocks, PyMC model assembly, results on disk.

Import the submodules themselves (:mod:`.calibrate`, :mod:`.psd_spec`, :mod:`.sampler`,
:mod:`.store`, ...): this package loads none of them, so reading a scene (which needs
only the specs) does not load PyMC and ArviZ.
"""
