"""ROS 2 parameters files (`--params-file`): which sections apply to a node, as rcl decides.

rcl gives a node the `ros__parameters` of every top-level key that matches its fully
qualified name: `torque_node:` is `/torque_node` (the root namespace only), `/cell_1/torque_node:`
that node alone, `/**/torque_node:` a torque_node in any namespace, `/**:` every node. That is
the ROS convention; what it costs a user is a file that silently does not apply (the node in
`/cell_1` reading `torque_node:` runs on its defaults). Node and replay use this one module
to say so, naming the sections found and the node's full name.
"""

from __future__ import annotations

import difflib
import functools
from pathlib import Path
import re
from typing import Any

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.textfile import DuplicateKeyError, read_text, unique_key_loader, yaml_error_line


class ParamsFileError(InputError):
    """A parameters file that is missing, unreadable, not YAML, or not a params file."""


class KeyGivenTwice(ParamsFileError):
    """A parameters file giving one key twice in a mapping: rcl takes it (the last one wins), so
    the node stops on it itself."""


def key_matches(key: str, fqn: str) -> bool:
    """rcl's node matching of one top-level key: '/**' any namespaces, '*' one name part; a
    key without a leading slash is taken from the root."""
    key = '/' + key.lstrip('/')
    pattern = re.escape(key).replace(r'/\*\*', '(/[^/]+)*').replace(r'\*', '[^/]+')
    return re.fullmatch(pattern, fqn) is not None or key == fqn


EXPONENT_FLOAT = re.compile(r'^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$')
"""A number with an exponent: a double to rcl (strtod), a string to PyYAML's YAML 1.1 unless
it has a dot and a signed exponent (1e9, 1.0e9, 5e0 were strings, 1.0e+9 a float)."""


@functools.cache
def _loader():
    # rcl keeps the last of a key given twice: a value pasted twice took whichever came last.
    class Loader(unique_key_loader()):
        pass
    Loader.add_implicit_resolver('tag:yaml.org,2002:float', EXPONENT_FLOAT, list('-+0123456789.'))
    return Loader


def load_values(text: str) -> Any:
    """YAML text (a params file, a `-p NAME:=VALUE` value) with its numbers typed as rcl types
    them: `-p contact.hold_s:=1e9` is a double to the node, so it is one to replay too."""
    import yaml

    return yaml.load(text, Loader=_loader())  # noqa: S506 - a SafeLoader with one more float form


def read(path: str | Path) -> dict[str, Any]:
    """The top-level mapping of a params file (node keys to sections)."""
    import yaml

    path = Path(path)
    try:
        doc = load_values(read_text(path))
    except FileNotFoundError as err:
        raise ParamsFileError(f'parameters file not found: {path}') from err
    except OSError as err:
        raise ParamsFileError(f'parameters file cannot be read: {path}: {err.strerror}') from err
    except DuplicateKeyError as err:
        raise KeyGivenTwice(f'parameters file {path}: {err}') from None
    except yaml.YAMLError as err:
        raise ParamsFileError(f'parameters file {path} is not valid YAML: {yaml_error_line(err)}') from None
    if not isinstance(doc, dict):
        raise ParamsFileError(f'parameters file {path} must map node names to ros__parameters')
    return doc


def _flatten(prefix: str, tree: dict, out: dict[str, Any]) -> None:
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            _flatten(name + '.', value, out)
        else:
            out[name] = value


def values_for(path: str | Path, fqn: str) -> tuple[dict[str, Any], str | None]:
    """(the parameter values the file gives the node `fqn`, dotted names; why none apply).

    Every matching section in file order, later ones overriding, as rcl. The reason is None
    when at least one section applies."""
    doc = read(path)
    values: dict[str, Any] = {}
    matched = False
    for key, section in doc.items():
        if not key_matches(str(key), fqn):
            continue
        if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'), dict):
            raise ParamsFileError(f'parameters file {path}: section {key!r} has no ros__parameters mapping')
        # rcl refuses a value there ("Cannot have a value before ros__parameters"): replay too.
        stray = [str(k) for k, v in section.items() if k != 'ros__parameters' and not isinstance(v, dict)]
        if stray:
            raise ParamsFileError(f'parameters file {path}: section {key!r} gives {", ".join(stray)} beside its '
                                  'ros__parameters: indent it under ros__parameters')
        matched = True
        _flatten('', section['ros__parameters'], values)
    return values, None if matched else no_section_reason(path, doc, fqn)


def no_section_reason(path: str | Path, doc: dict[str, Any], fqn: str) -> str:
    """Why no section of `doc` applies to `fqn`, with what would."""
    node = fqn.rsplit('/', 1)[-1]
    keys = [str(k) for k in doc]
    found = ', '.join(f'"{k}:" (applies to {_applies_to(k)})' for k in keys) or 'none'
    hints = []
    for key in keys:
        name = key.rstrip('/').rsplit('/', 1)[-1]
        if name == node:
            continue
        if difflib.get_close_matches(name, [node], n=1, cutoff=0.75):
            hints.append(f'"{key}" looks like a misspelling of "{node}"')
    hint = ('; ' + '; '.join(hints)) if hints else ''
    return (f'parameters file {path} has no section for the node {fqn}: its sections are {found}{hint}. '
            f'Use "/**/{node}:" for a {node} in any namespace, or "{fqn}:" for this one.')


def _applies_to(key: str) -> str:
    key = '/' + key.lstrip('/')
    if key == '/**':
        return 'every node'
    if '*' in key:
        return f'nodes matching {key}'
    return f'the node {key} only'


def params_files_of(argv: list[str]) -> list[str]:
    """The `--params-file` paths of a ROS command line (after `--ros-args`, until `--`)."""
    files, inside = [], False
    for i, arg in enumerate(argv):
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and arg == '--params-file' and i + 1 < len(argv):
            files.append(argv[i + 1])
    return files
