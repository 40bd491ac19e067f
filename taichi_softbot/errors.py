"""User-facing errors: each one is printed as a single line by the command-line tools."""
import argparse


class SoftbotError(Exception):
    """Base of every error caused by user input (files, configs, names); never a bug."""

    def __str__(self) -> str:
        # one line whatever the message quotes (a YAML key "\r", a parser's message)
        text = super().__str__()
        return " ".join(text.split()) if "\n" in text or "\r" in text else text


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


def os_error_line(exc: OSError) -> str:
    """One line for a file-system error the command line did not foresee: path and reason."""
    where = exc.filename if exc.filename is not None else "file system"
    return f"{where}: {exc.strerror or type(exc).__name__}"


def one_line(exc: BaseException) -> str:
    """An error message on one line (a message of several lines, as YAML's, is joined)."""
    return " ".join(str(exc).split()) or type(exc).__name__


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line and exit code 2, as every other input
    error of the command lines."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")
