"""Stereo data: file formats (:mod:`ninet.io`), datasets in their shipped layouts, synthetic scenes, normal ground truth."""
