"""The project's exception types.

The library raises these and never exits; the CLI maps each to one line on stderr and
exit code 2 (``ninet_cli.main``).
"""

from __future__ import annotations


class NinetError(Exception):
    """Base class of every error ninet raises for bad input or configuration.

    ``exit_code`` is what ``ninet`` exits with after printing the one line: 2 (bad input) unless a
    subclass says otherwise.
    """

    exit_code = 2


class UnknownVariantError(NinetError, KeyError):
    """A variant name that is not in the registry."""

    def __init__(self, name: str, known: list[str]):
        self.name = name
        self.known = known
        super().__init__(f"unknown variant '{name}'; known variants: {', '.join(known)}")

    def __str__(self) -> str:  # KeyError would add quotes
        return self.args[0]


class ConfigError(NinetError, ValueError):
    """An invalid model option, override or variant file."""


class ShapeError(NinetError, ValueError):
    """A tensor whose shape does not match what a public function documents."""


class CheckpointError(NinetError):
    """A checkpoint that cannot be read, or does not fit the model it is loaded into."""


class DataError(NinetError):
    """A dataset file or folder that cannot be read: the message names the file and the problem."""


class OnnxError(NinetError):
    """An ONNX export that cannot be written, read, run, or does not match PyTorch (``ninet.export``)."""


class DistributedError(NinetError):
    """A multi-process job that cannot go on: a peer died or hung past the process-group timeout (exit 1)."""

    exit_code = 1
