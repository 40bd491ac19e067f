"""Example plugin of taichi-softbot: a (1+lambda) evolution strategy (see docs/plugins.md)."""
from .es import OnePlusLambdaConfig, OnePlusLambdaES

__all__ = ["OnePlusLambdaConfig", "OnePlusLambdaES"]
