"""NINet's modules, one concept per file; :class:`NINet` assembles them."""

from ninet.models.ninet import NINet
from ninet.models.output import StereoOutput

__all__ = ["NINet", "StereoOutput"]
