"""Reading a text file a user names (a URDF, a model file, a program, a parameters file), and
this package's own YAML formats read strictly (load_strict_yaml).

One reader so that every wrong path fails the same way, as an OSError whose strerror the
caller puts in its one line: read whole, `-p model_file:=/dev/zero` grew the node to 24 GB
before the kernel killed it, and a binary file (a bag's .db3 given as --model) ended in a
UnicodeDecodeError traceback.
"""

from __future__ import annotations

from collections.abc import Hashable
import errno
import functools
from pathlib import Path
import re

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


class DuplicateKeyError(ValueError):
    """A YAML mapping that gives one key twice."""


def load_strict_yaml(text: str):
    """YAML of this package's own formats (program files, model files): a key given twice in a
    mapping is refused, naming it and its line. PyYAML keeps the last one silently, so a seam's
    `speed_m_s:` pasted twice, or a model's joint written twice, took whichever came last.

    Raises:
        DuplicateKeyError: with the key and its line; yaml.YAMLError: not YAML.
    """
    import yaml

    return yaml.load(text, Loader=_strict_loader())  # noqa: S506 - a SafeLoader that refuses duplicates


@functools.cache
def unique_key_loader():
    """yaml.SafeLoader refusing a key given twice in a mapping (DuplicateKeyError): the base of
    every loader of this package's YAML (its own formats, ROS parameters files)."""
    import yaml

    class UniqueKeyLoader(yaml.SafeLoader):
        def construct_mapping(self, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                if isinstance(key, Hashable) and key in seen:
                    raise DuplicateKeyError(f'key {key!r} given twice (line {key_node.start_mark.line + 1}): '
                                            'YAML would keep only the last')
                if isinstance(key, Hashable):
                    seen.add(key)
            return super().construct_mapping(node, deep)
    return UniqueKeyLoader


def yaml_error_line(err) -> str:
    """A yaml.YAMLError in one line: what and where (PyYAML's own text takes several, with carets)."""
    mark = getattr(err, 'problem_mark', None)
    problem = getattr(err, 'problem', None) or str(err).splitlines()[0]
    return f'line {mark.line + 1}, column {mark.column + 1}: {problem}' if mark is not None else problem


@functools.cache
def _strict_loader():
    class StrictLoader(unique_key_loader()):
        pass

    # YAML 1.2's floats: PyYAML (YAML 1.1) reads a plain 5e-3 (no dot) as a string, and a
    # reader that took strings as numbers took a quoted "0.3" too. Quoted scalars stay strings.
    StrictLoader.add_implicit_resolver(
        'tag:yaml.org,2002:float', re.compile(r'^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$'),
        list('-+0123456789.'))
    return StrictLoader
