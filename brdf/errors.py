"""The toolkit's named exceptions. The CLI turns any `BRDFError` into one line and exit code 2."""


class BRDFError(Exception):
    """Base class of every error the toolkit raises on purpose."""


class InvalidParameterError(BRDFError, ValueError):
    """A parameter or argument is outside its allowed range; the message names both."""


class UnknownNameError(BRDFError, KeyError):
    """An unknown model, material, metric, solver or scene name; the message lists the choices."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class DataFormatError(BRDFError, ValueError):
    """A data file is unreadable, truncated, oversized, has a wrong header or non-finite values."""


class OutputError(BRDFError, OSError):
    """An output path exists (without --force) or cannot be written."""


class LLVMUnavailableError(BRDFError, RuntimeError):
    """Dr.Jit found no usable libLLVM (>= 16) for Mitsuba's CPU variant."""


class FitError(BRDFError, RuntimeError):
    """A fit could not be set up (e.g. no samples left after masking)."""
