"""HyperNEAT: substrates (substrate), CPPN -> substrate network (expression), the `hyperneat`
decoder (decoder) and optimiser (optimizer). Importing the package registers both."""
from . import decoder, expression, optimizer, substrate  # noqa: F401  (registrations)
from .expression import Expresser, ExpressionOptions, SubstrateNetwork
from .optimizer import HyperNEAT, HyperNEATConfig
from .substrate import Substrate, load_substrate

__all__ = ["Expresser", "ExpressionOptions", "SubstrateNetwork", "HyperNEAT", "HyperNEATConfig",
           "Substrate", "load_substrate"]
