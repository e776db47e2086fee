"""Reading a text file a user names (a URDF, a model file, a program, a parameters file).

One reader so that every wrong path fails the same way, as an OSError whose strerror the
caller puts in its one line: read whole, `-p model_file:=/dev/zero` grew the node to 24 GB
before the kernel killed it, and a binary file (a bag's .db3 given as --model) ended in a
UnicodeDecodeError traceback.
"""

from __future__ import annotations

import errno
from pathlib import Path

MAX_TEXT_BYTES = 16_000_000
"""The largest text file read, bytes: a URDF with its meshes referenced (not inlined) is well
under 1 MB, a model file or a program a few kB."""


def read_text(path: str | Path, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The UTF-8 text of the file at `path`, at most max_bytes read.

    Raises:
        OSError: the file cannot be opened or read (FileNotFoundError, IsADirectoryError, ...),
            is larger than max_bytes (errno EFBIG), or is not UTF-8 text (errno EILSEQ);
            strerror says which.
    """
    with open(path, 'rb') as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise OSError(errno.EFBIG, f'larger than {max_bytes} bytes: not a text file of this kind', str(path))
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as err:
        raise OSError(errno.EILSEQ, f'not UTF-8 text (byte {err.start} is 0x{data[err.start]:02x}): '
                      'a binary file?', str(path)) from None
