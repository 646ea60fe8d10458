"""The exceptions sdfm raises. Every one derives from :class:`SdfmError`; each also derives from
the built-in class a caller would expect (``OSError`` for files, ``ValueError`` for bad values).
The native module raises these by name (native/python/src/bridge.rs)."""


class SdfmError(Exception):
    """Base class of every sdfm error."""


class SdfmIOError(SdfmError, OSError):
    """A file could not be read or written."""


class SdfmFormatError(SdfmError, ValueError):
    """A file's content is malformed (the message names the file and where)."""


class SdfmValueError(SdfmError, ValueError):
    """An argument or field has a value sdfm cannot use."""


class SdfmTorchError(SdfmError, RuntimeError):
    """libtorch reported an error."""


class SdfmCancelled(SdfmError):
    """The work was cancelled (e.g. from a progress callback)."""


class SdfmInternalError(SdfmError, RuntimeError):
    """A bug in sdfm: a Rust panic caught at the boundary."""


class SdfmWarning(UserWarning):
    """Work went on, but something deserves a look: e.g. a model or dataset file without sdfm's
    whole-file checksum (written before it) loaded unverified; the message names the file."""


class SdfmNotInstalledError(SdfmError, ImportError):
    """The native module or PyTorch is missing; the message says how to install it."""
