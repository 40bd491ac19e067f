"""User-facing errors: each one is printed as a single line by the command-line tools."""


class SoftbotError(Exception):
    """Base of every error caused by user input (files, configs, names); never a bug."""


class MorphologyError(SoftbotError):
    """A morphology file or array that cannot be simulated (names the file and the problem)."""


class PresetError(SoftbotError):
    """A preset (physical setup) that is unknown or has a bad value."""


class ConfigError(SoftbotError):
    """A run or experiment configuration with an unknown key, a wrong type or a bad value."""


class RegistryError(SoftbotError):
    """An unknown name asked of a registry (optimiser, metric, engine, ...)."""


class SimulationError(SoftbotError):
    """A simulation that cannot be set up (the batch's shapes disagree, for instance)."""
