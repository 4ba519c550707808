"""The one exception type users see.

Every problem with the user's input (a file, a frame, an argument) is raised as an
:class:`EnvstrataError` whose message names the thing and the problem in one line.
The CLI prints that line and exits with code 2; anything else is a bug.
"""

import struct
import zipfile
import zlib


class EnvstrataError(Exception):
    """A clear, one-line problem with the user's input or request."""


class InputFileError(EnvstrataError):
    """A file cannot be read, is corrupt, or holds a map we cannot use."""


class SequenceError(EnvstrataError):
    """A sequence specification matches no frames, or its frames disagree."""


class DataError(EnvstrataError):
    """A named data set is missing under ENVSTRATA_DATA or fails its checksum."""


#: What reading a damaged ``.npz`` raises: a truncated or bit-flipped archive fails its zip
#: structure or its CRC-32 (BadZipFile), its compressed stream (zlib.error), a header field
#: (NotImplementedError, RuntimeError: "encrypted", struct.error), or ends early.
DAMAGED_NPZ = (OSError, ValueError, KeyError, EOFError, RuntimeError, struct.error, zipfile.BadZipFile, zlib.error)


def first_line(message) -> str:
    """The first line of an error message (a library's text or an exception) for a one-line
    report; an exception with no text gives its type name."""
    text = str(message).strip()
    if text:
        return text.splitlines()[0]
    return type(message).__name__ if isinstance(message, BaseException) else ""
