"""The one output guard every writer of this package goes through.

What `--force` may replace, where an output is written before it is complete, how it is put
in place, and what a killed process left behind. The rules:

- An existing output is replaced only with force, and only when it is what this package
  writes there: a ROS 2 bag directory this package wrote (metadata.yaml whose custom_data
  carries WRITER_KEY, the storage files it lists and nothing else; a bag `ros2 bag record` made is
  the user's), a report folder this package marked, a summary table, model file or plot it
  wrote (known by its header line or, for a PNG, its metadata). A plain file, a
  folder holding anything else, a symbolic link, the filesystem root: refused, force or not,
  with the reason. An empty folder holds nothing to lose: force replaces it (a report may
  go into one without force, as `mkdir rep; rv12l report -o rep` always did).
- An output is never the input, a folder holding the input, a path inside the input, nor
  the same as, inside or around another output of the same command.
- Everything is written under a hidden temporary sibling `.NAME.partial-<pid>` and renamed
  into place only once complete; an old output is moved aside (`.NAME.old-<pid>`) and
  removed only after the new one is in place.
- Such siblings left by processes that no longer run (kill -9, power loss) are removed by
  the next claim of the same path, and said; an `.old-` one whose replacement never
  arrived is put back, since it is the user's previous output.
- A bag's storage file is named as `ros2 bag record` names it: NAME/NAME_0.mcap (.db3).
- A failure of the disk (full, read-only, no permission) is a WriteFailed: one line, exit
  status 3, nothing half-written left.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
import os
from pathlib import Path
import re
import shutil
import sqlite3

from rv12l_dynamics.errors import Rv12lError

EXIT_WRITE_FAILED = 3
"""Exit status of a command whose output could not be written (2 is a refusal or bad input)."""

REPORT_MARKER = '.rv12l_report'
"""The file that marks a folder as a report this package wrote (so --force may replace it)."""

_LEFTOVER = re.compile(r'^\.(?P<name>.+)\.(?P<tag>partial|old|new)-(?P<pid>\d+)$')


class OutputError(Rv12lError):
    """An output path refused: taken without --force, or not something --force may replace."""


class WriteFailed(Rv12lError):
    """An output the disk would not take (full, read-only, no permission, I/O error)."""

    exit_status = EXIT_WRITE_FAILED


@dataclass(frozen=True)
class Kind:
    """What a writer puts at its path, and how to tell an existing one this package wrote.

    Attributes:
        noun: How messages name it ('output bag', 'report folder').
        foreign: path -> None when the existing thing at path is one of ours (replaceable),
            else the reason it is not, e.g. 'holds notes.txt'.
        without_force: An existing one of ours is replaced without --force (no writer does so
            today: a summary table, model or plot of an earlier run is kept unless --force).
        empty_without_force: An existing empty folder is taken without --force.
        file: The output is one file (else a folder).
    """

    noun: str
    foreign: Callable[[Path], str | None]
    without_force: bool = False
    empty_without_force: bool = False
    file: bool = False


@dataclass
class Target:
    """A claimed output path: checked, with what was cleaned up beside it (`notes`)."""

    path: Path
    kind: Kind
    force: bool
    notes: list[str] = field(default_factory=list)

    def __fspath__(self) -> str:
        return str(self.path)


WRITER_KEY = 'rv12l_dynamics.writer'
"""custom_data key every bag this package writes carries (bags/writer.py): only such a bag may
--force replace; a bag recorded by `ros2 bag record` or another tool is the user's."""
WRITER_MARK = 'rv12l_dynamics'


def _bag_info(metadata: Path) -> tuple[list[str], bool] | str:
    """The storage files a bag's metadata.yaml lists and whether this package wrote the bag
    (its custom_data carries WRITER_KEY), or why the metadata cannot be read. Parsed once: a
    replay's metadata holds every event it found (25 MB for 30 events a second)."""
    from ruamel.yaml import YAML

    try:
        doc = YAML(typ='safe').load(metadata.read_text(encoding='utf-8'))
        info = doc['rosbag2_bagfile_information']
        files = [str(f) for f in info['relative_file_paths']]
    except Exception as err:  # noqa: BLE001 - any unreadable metadata is a reason to refuse
        return f'its metadata.yaml is not a rosbag2 one ({type(err).__name__})'
    try:
        custom = info.get('custom_data') or {}
        ours = custom.get(WRITER_KEY) == WRITER_MARK
    except Exception:  # noqa: BLE001 - unreadable: not known to be ours
        ours = False
    return files, ours


def bag_foreign(path: Path) -> str | None:
    """None for a ROS 2 bag directory this package wrote (its metadata's custom_data says so),
    holding nothing but its metadata and storage files."""
    if not (path / 'metadata.yaml').is_file():
        return 'not a ROS 2 bag directory (no metadata.yaml)'
    info = _bag_info(path / 'metadata.yaml')
    if isinstance(info, str):
        return info
    listed, ours = info
    if not ours:
        return ('a bag this package did not write (recorded by ros2 bag or another tool, or by a version '
                'before the mark): --force replaces only bags rv12l_dynamics wrote')
    # sqlite's journal files sit beside a .db3 that was open when its writer died.
    own = {'metadata.yaml', *listed, *(f + s for f in listed for s in ('-wal', '-shm', '-journal'))}
    extra = sorted(p.name + ('/' if p.is_dir() else '') for p in path.iterdir() if p.name not in own)
    if extra:
        return f'a bag directory that also holds {", ".join(extra[:3])}{" ..." if len(extra) > 3 else ""}'
    return None


BAG = Kind('output bag', bag_foreign)


def report_kind(files: Sequence[str]) -> Kind:
    """The Kind of a report folder whose files are `files` (plus the marker)."""

    def foreign(path: Path) -> str | None:
        names = {p.name for p in path.iterdir()}
        if REPORT_MARKER not in names:
            return f'not a report folder of rv12l (no {REPORT_MARKER})'
        extra = sorted(names - set(files) - {REPORT_MARKER})
        if extra:
            return f'a report folder that also holds {", ".join(extra[:3])}{" ..." if len(extra) > 3 else ""}'
        return None

    return Kind('report folder', foreign, empty_without_force=True)


def _inside(a: Path, b: Path) -> bool:
    return a == b or b in a.parents


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _size_mb(path: Path) -> float:
    if path.is_file():
        return path.stat().st_size / 1e6
    return sum(p.stat().st_size for p in path.rglob('*') if p.is_file()) / 1e6


def _remove(path: Path) -> None:
    """Remove a file or folder if there, as rmtree(ignore_errors=True) does: a cleanup that
    fails (a read-only disk) must not hide the error that called for it."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        try:
            path.unlink()
        except OSError:
            pass


def clean_leftovers(path: Path) -> list[str]:
    """Remove the temporary siblings of `path` that ended processes left; say what was done."""
    notes: list[str] = []
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return notes
    for p in sorted(entries):
        m = _LEFTOVER.match(p.name)
        if not m or m['name'] != path.name:
            continue
        pid = int(m['pid'])
        if pid == os.getpid():
            continue
        if _pid_alive(pid):
            notes.append(f'{p} belongs to process {pid}, which is running: left alone')
            continue
        if m['tag'] == 'old' and not path.exists() and not path.is_symlink():
            os.rename(p, path)
            notes.append(f'put {path} back from {p.name}: process {pid} ended while replacing it')
            continue
        size = _size_mb(p)
        _remove(p)
        notes.append(f'removed {p} ({size:.1f} MB), left by process {pid}, which ended')
    return notes


def claim(path: str | Path, kind: Kind, force: bool = False, inputs: Sequence[str | Path] = (),
          others: Sequence[tuple[str, str | Path | None]] = ()) -> Target:
    """Check that `path` may take a new `kind` output; clean what dead processes left there.

    Args:
        path: The output path.
        kind: What goes there (BAG, a report_kind, ...).
        force: Replace an existing one of ours.
        inputs: What the command reads: never written over, into or around.
        others: (option, path) of the command's other outputs (path None: none).

    Raises:
        OutputError: the one-line reason the path is refused.
    """
    if isinstance(path, Target):
        return path
    path = Path(os.path.abspath(path))
    what = f'{kind.noun} {path}'
    if path == path.parent:
        raise OutputError(f'{what}: the filesystem root cannot be an output')
    real = _real(path)
    places = [(f'the input {given}', given) for given in inputs]
    places += [(f'the {option} output {other}', other) for option, other in others if other is not None]
    for name, given in places:
        other = _real(Path(given))
        if real == other:
            raise OutputError(f'{what} is {name} itself')
        if _inside(other, real):
            raise OutputError(f'{what} holds {name}: not written there, force or not')
        if _inside(real, other):
            raise OutputError(f'{what} is inside {name}: not written there')
    if not path.parent.is_dir():
        raise OutputError(f'{what}: directory {path.parent} does not exist')
    notes = clean_leftovers(path)
    if path.is_symlink():
        raise OutputError(f'{what} is a symbolic link: not replaced, force or not')
    if path.exists():
        empty = path.is_dir() and not any(path.iterdir())
        if kind.file and path.is_dir():
            raise OutputError(f'{what} is a folder: not replaced, force or not')
        if empty:
            if not (force or kind.empty_without_force):
                raise OutputError(f'{what} already exists (an empty folder); pass --force to replace it')
        elif not (kind.file or path.is_dir()):
            raise OutputError(f'{what} is an existing file, not a folder: not replaced, force or not')
        elif (reason := kind.foreign(path)) is not None:
            raise OutputError(f'{what} exists and is {reason}: not replaced, force or not')
        elif not (force or kind.without_force):
            raise OutputError(f'{what} already exists; pass --force to replace it')
    return Target(path, kind, force, notes)


def output_folder(path: str | Path, inputs: Sequence[str | Path] = ()) -> Path:
    """A folder that receives several outputs (each then claimed on its own), made if missing.

    Raises:
        OutputError: `path` is an input, inside one, a file, or its parent does not exist.
    """
    path = Path(os.path.abspath(path))
    real = _real(path)
    what = f'output folder {path}'
    for given in inputs:
        other = _real(Path(given))
        if real == other or _inside(real, other):
            raise OutputError(f'{what} is {"" if real == other else "inside "}the input {given}: not written there')
    if path.exists() and not path.is_dir():
        raise OutputError(f'{what} is an existing file, not a folder')
    if not path.parent.is_dir():
        raise OutputError(f'{what}: directory {path.parent} does not exist')
    try:
        path.mkdir(exist_ok=True)
    except OSError as err:
        raise OutputError(f'{what} cannot be made: {err.strerror}') from err
    return path


def first_line_foreign(header: str, what: str) -> Callable[[Path], str | None]:
    """A Kind.foreign for a file this package writes, known by its first line's start; `what`
    names it in the reason ('a table of rv12l')."""

    def foreign(path: Path) -> str | None:
        try:
            with path.open(encoding='utf-8', errors='replace') as f:
                first = f.readline()
        except OSError as err:
            return f'unreadable ({err.strerror})'
        return None if first.startswith(header) else f'not {what} (its first line is not "{header}...")'

    return foreign


def table_kind(header: str) -> Kind:
    """The Kind of a CSV file this package writes, known by its header's start: replaced only
    with --force, as every other output is."""
    return Kind('summary table', first_line_foreign(header, 'a table of rv12l'), file=True)


PNG_METADATA = {WRITER_KEY: WRITER_MARK}
"""The tEXt entry every PNG this package writes outside a report folder carries (give it to
matplotlib's savefig(metadata=...)): only such a PNG may --force replace."""


def png_foreign(path: Path) -> str | None:
    """None for a PNG file this package wrote (its PNG_METADATA entry says so)."""
    if path.suffix.lower() != '.png':
        return 'not a .png file'
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            text = dict(getattr(im, 'text', {}) or {})
    except (OSError, UnidentifiedImageError, ValueError) as err:
        return f'not a PNG image ({type(err).__name__})'
    if text.get(WRITER_KEY) != WRITER_MARK:
        return 'a PNG image this package did not write'
    return None


PLOT = Kind('plot', png_foreign, file=True)


def sibling(path: Path, tag: str) -> Path:
    return path.with_name(f'.{path.name}.{tag}-{os.getpid()}')


def is_write_failure(err: BaseException) -> bool:
    """Whether `err` is the disk refusing a write (as opposed to a bug or a bad input)."""
    if isinstance(err, OSError):
        return True
    if isinstance(err, sqlite3.DatabaseError):
        text = str(err).lower()
        return any(s in text for s in ('full', 'readonly', 'read-only', 'disk i/o', 'unable to open'))
    return False


def failure_text(err: BaseException) -> str:
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    return str(err) or type(err).__name__


class Staging:
    """A Target's output being written under `.NAME.partial-<pid>`; commit() puts it in place.

    inner: the staged output is `<partial>/inner`, the partial folder only holding it (a bag
    is written so, rosbags naming its storage file after the folder it writes); else the
    partial path itself is the output (`directory`: created as a folder).
    """

    def __init__(self, target: Target, inner: str | None = None, directory: bool = False) -> None:
        self.target = target
        self.partial = sibling(target.path, 'partial')
        _remove(self.partial)
        try:
            if inner is not None or directory:
                self.partial.mkdir()
        except OSError as err:
            raise WriteFailed(f'cannot write {target.kind.noun} {target.path}: {failure_text(err)}') from err
        self.path = self.partial / inner if inner is not None else self.partial

    def commit(self) -> Path:
        """Rename the complete output into place, the old one (checked again) removed after."""
        dest, kind = self.target.path, self.target.kind
        try:
            old = None
            if dest.exists() or dest.is_symlink():
                # Checked again: minutes may have passed since the claim.
                claim(dest, kind, self.target.force)
                if not dest.is_dir() or any(dest.iterdir()) or not self.path.is_dir():
                    old = sibling(dest, 'old')
                    os.rename(dest, old)
            try:
                os.rename(self.path, dest)
            except OSError:
                if old is not None:
                    os.rename(old, dest)
                raise
            if self.path != self.partial:
                self.partial.rmdir()
            if old is not None:
                _remove(old)
        except BaseException as err:
            self.abort()
            if is_write_failure(err):
                raise WriteFailed(f'cannot write {kind.noun} {dest}: {failure_text(err)}') from err
            raise
        return dest

    def abort(self) -> None:
        _remove(self.partial)


@contextmanager
def staged(target: Target, inner: str | None = None, directory: bool = False) -> Iterator[Path]:
    """Yield the temporary path to write; commit on success, remove it on any failure (a
    failure of the disk raised as WriteFailed)."""
    stage = Staging(target, inner, directory)
    try:
        yield stage.path
    except BaseException as err:
        stage.abort()
        if is_write_failure(err):
            raise WriteFailed(f'cannot write {target.kind.noun} {target.path}: {failure_text(err)}') from err
        raise
    stage.commit()


def bag_inner(target: Target) -> str:
    """The folder name a bag is written under so that its storage file is NAME_0.<ext>, as
    `ros2 bag record` names it (rosbags names it after the folder)."""
    return f'{target.path.name}_0'


def staged_bag(target: Target) -> Iterator[Path]:
    """staged() for a bag: yields the path to give rosbags' Writer."""
    return staged(target, inner=bag_inner(target))
