"""Output folders: checked and locked before any work, and never a user's file lost.

Every command with ``--out DIR`` (``bench``, ``replay``, ``tune``, ``sweep``, and ``report`` on its folder)
writes into a folder of its own:

* DIR may be new, empty, or a folder impactid wrote before for the same command: it holds a manifest,
  ``.impactid.json``, listing each file impactid wrote there with its SHA-256.  Anything else (a file, a
  non-empty folder of the user's, ``~``, ``.``, a folder of another command's results) is refused with a
  one-line reason, before any work starts.
* A file is impactid's only while its content still has the digest the manifest recorded.  A listed file
  whose digest differs (edited since, or a manifest that lists a user's file) is the user's: it is never
  overwritten nor deleted.  A file the manifest does not list is never touched either; a run that would
  replace one is refused (before any work for the files each command always writes, at the latest before
  the first file is moved).  Files of an earlier run that this run does not write again are removed only
  when they are still impactid's.
* Symbolic links are never followed out of the folder: a link where impactid would write (a file, or a
  folder on the way to one, such as ``figures``) refuses the run.  DIR itself may be a link (the user
  named it).
* A lock (``flock`` on ``.impactid.lock`` in DIR) is taken when the command starts, before any work, and
  keeps a second run out of the folder (refused at once); the lock file is removed when the run ends, and
  a folder the run created is removed again when the run fails before writing anything.
* Files are written into a staging folder inside DIR and moved into place one by one (each move
  atomic) between two manifests: the first accepts the old and the new content of each file, the last
  lists what was written, so a run killed between two moves leaves every file recognised as impactid's;
  a failure removes the staging folder.  Staging folders left by a killed
  run (its process is gone) are removed by the next run.
* New files and folders get the permissions the user's umask gives.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

MANIFEST = ".impactid.json"
LOCK = ".impactid.lock"
STAGING_PREFIX = ".impactid-staging-"
MANIFEST_VERSION = 2
MAX_MANIFEST_BYTES = 10_000_000
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
"""Names that may become part of a path: letters, digits, ``.``, ``_``, ``-``; at most 64; no leading dot."""


class OutputError(ValueError):
    """An output folder impactid may not write (one-line message)."""


def check_name(name: str, what: str = "name") -> str:
    """``name`` if it is safe as one path component (see :data:`SAFE_NAME`), else OutputError."""
    if not isinstance(name, str) or not SAFE_NAME.fullmatch(name) or name in (".", ".."):
        raise OutputError(f"{what} {name!r} cannot name a file: use letters, digits, '.', '_' and '-' "
                          "(at most 64, not starting with '.')")
    return name


# ------------------------------------------------------------------------------------------ manifest
@dataclass(frozen=True)
class Manifest:
    """What an earlier run recorded in ``.impactid.json``.

    Attributes
    ----------
    kind : str or None
        The command that wrote the folder (``"bench"``, ``"replay"``, ...).
    files : dict of str to (str or None)
        Each listed file (relative path) and the SHA-256 recorded for it (None: a manifest without
        digests, whose entries cannot be verified).
    """

    kind: str | None
    files: dict[str, str | None] = field(default_factory=dict)
    pending: dict[str, frozenset[str]] = field(default_factory=dict)
    """Digests a file may also have: a commit in progress lists the old and the new content of each file it
    moves, so that a run killed between two moves leaves no file of impactid's unrecognised."""


def file_digest(path: Path) -> str | None:
    """SHA-256 of a regular file (never through a symbolic link); None when ``path`` is not one."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        digest = hashlib.sha256()
        while chunk := os.read(fd, 1 << 20):
            digest.update(chunk)
        return digest.hexdigest()
    finally:
        os.close(fd)


def read_manifest(folder: Path) -> Manifest | None:
    """The manifest of ``folder``, or None when it has none impactid could have written."""
    path = folder / MANIFEST
    if path.is_symlink() or not path.is_file():
        return None
    try:
        if path.stat().st_size > MAX_MANIFEST_BYTES:
            return None
        data = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return None
    if not (isinstance(data, dict) and data.get("written_by") == "impactid"):
        return None
    kind = data.get("kind") if isinstance(data.get("kind"), str) else None
    files = data.get("files")
    if isinstance(files, list):  # version 1: names only, nothing to verify them by
        return Manifest(kind, {f: None for f in files if isinstance(f, str)})
    if not isinstance(files, dict):
        return None
    pending = data.get("pending") if isinstance(data.get("pending"), dict) else {}
    return Manifest(kind, {f: (d if isinstance(d, str) else None) for f, d in files.items() if isinstance(f, str)},
                    {f: frozenset(d for d in ds if isinstance(d, str)) for f, ds in pending.items()
                     if isinstance(f, str) and isinstance(ds, list)})


def _inside(folder: Path, relative: str) -> bool:
    parts = Path(relative).parts
    return bool(parts) and not Path(relative).is_absolute() and ".." not in parts


def link_on_the_way(folder: Path, relative: str) -> str | None:
    """The first path (relative to ``folder``) on the way to ``relative``, itself included, that is a
    symbolic link; None when there is none."""
    current = folder
    parts = Path(relative).parts
    for i, part in enumerate(parts):
        current = current / part
        if current.is_symlink():
            return str(Path(*parts[:i + 1]))
        if not current.exists():
            return None
    return None


def owned(folder: Path, manifest: Manifest | None) -> dict[str, str]:
    """The listed files that are still impactid's (regular files, not reached through a link, with the
    recorded digest), with their digests."""
    if manifest is None:
        return {}
    out = {}
    for relative in set(manifest.files) | set(manifest.pending):
        accepted = {manifest.files.get(relative)} | set(manifest.pending.get(relative, ()))
        accepted.discard(None)
        if not accepted or not _inside(folder, relative) or link_on_the_way(folder, relative):
            continue
        digest = file_digest(folder / relative)
        if digest in accepted:
            out[relative] = digest
    return out


def owned_files(folder: str | os.PathLike[str]) -> list[str] | None:
    """Files impactid wrote in ``folder`` and that are still as it wrote them, or None if it has no manifest."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    return None if manifest is None else sorted(owned(folder, manifest))


def _why_not_ours(folder: Path, relative: str, manifest: Manifest | None) -> str:
    if manifest is not None and relative in manifest.files:
        if manifest.files[relative] is None:
            return "listed by a manifest without digests, so not known to be impactid's"
        return "changed since impactid wrote it (its SHA-256 differs from the manifest's)"
    return "not written by impactid (the manifest does not list it)"


def _check_targets(folder: Path, label: str, relatives: Iterable[str], manifest: Manifest | None,
                   mine: dict[str, str]) -> None:
    """Refuse when writing any of ``relatives`` would go through a link or replace a file that is not impactid's."""
    for relative in relatives:
        link = link_on_the_way(folder, relative)
        if link is not None:
            raise OutputError(f"--out {label}: {link} is a symbolic link; impactid does not write through links "
                              "(remove it, or give another folder)")
        target = folder / relative
        if target.is_dir():
            raise OutputError(f"--out {label}: {relative} is a folder where impactid writes a file; refusing to replace it")
        if target.exists() and relative not in mine:
            raise OutputError(f"--out {label}: refusing to replace {relative}: {_why_not_ours(folder, relative, manifest)}")


# ---------------------------------------------------------------------------------------- the checks
def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def check_output_folder(path: str | os.PathLike[str], kind: str | None = None, writes: Sequence[str] = ()) -> Path:
    """Refuse, before any work, a folder impactid may not write (see the module docstring).

    Parameters
    ----------
    path : path-like
        The ``--out`` folder.
    kind : str or None
        The command that will write it: a folder of another command's results is refused.
    writes : sequence of str
        Files (relative paths) the command always writes: refused now if one is in the way.
    """
    folder = Path(path).expanduser()
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"--out {path}: is a file, not a folder (impactid writes a folder of results)")
    if not folder.is_dir():
        parent = folder.parent
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise OutputError(f"--out {path}: cannot create the folder ({parent} is not writable)")
        return folder
    try:
        entries = [e.name for e in folder.iterdir()]
    except OSError as exc:
        raise OutputError(f"--out {path}: cannot list the folder ({exc.strerror})") from None
    own = {MANIFEST, LOCK}
    foreign = [e for e in entries if e not in own and not e.startswith(STAGING_PREFIX)]
    manifest = read_manifest(folder)
    if foreign and manifest is None:
        raise OutputError(f"--out {path}: is a non-empty folder impactid did not write ({len(foreign)} entries, "
                          f"e.g. {sorted(foreign)[0]!r}); give a new or empty folder")
    if manifest is not None and kind is not None and manifest.kind not in (None, kind):
        raise OutputError(f"--out {path}: holds the results of impactid {manifest.kind}; give {kind} a folder of its own")
    for name in (MANIFEST, LOCK):
        if (folder / name).is_symlink():
            raise OutputError(f"--out {path}: {name} is a symbolic link; impactid does not write through links")
    if manifest is not None:
        for relative in manifest.files:
            link = link_on_the_way(folder, relative) if _inside(folder, relative) else None
            if link is not None:
                raise OutputError(f"--out {path}: {link} is a symbolic link; impactid does not write through links "
                                  "(remove it, or give another folder)")
    _check_targets(folder, str(path), writes, manifest, owned(folder, manifest))
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"--out {path}: the folder is not writable")
    return folder


# --------------------------------------------------------------------------------------- the folder
class OutputFolder:
    """Write a results folder safely: a context manager entered when the command starts (it checks and
    locks the folder), files staged with :meth:`path` / :meth:`write_text`, :meth:`commit` at the end.

    Parameters
    ----------
    path : path-like
        The folder (checked by :func:`check_output_folder`).
    kind : str
        What impactid writes there (``"bench"``, ``"sweep"``, ...), recorded in the manifest.
    writes : sequence of str
        Files the command always writes (checked before any work).
    keep : sequence of str
        Files of the earlier run to keep as they are (listed again when still impactid's, never removed):
        what ``report`` reads.
    """

    def __init__(self, path: str | os.PathLike[str], kind: str, writes: Sequence[str] = (),
                 keep: Sequence[str] = ()) -> None:
        self.label = str(path)
        self.kind = kind
        self.writes = tuple(writes)
        self.keep = tuple(keep)
        self.folder = check_output_folder(path, kind, self.writes)
        self._lock_fd: int | None = None
        self._created = False
        self._committed = False
        self.staging: Path | None = None

    def __enter__(self) -> "OutputFolder":
        if not self.folder.is_dir():
            self.folder.mkdir(parents=True, exist_ok=True)
            self._created = True
        try:
            self._lock()
            check_output_folder(self.folder, self.kind, self.writes)  # again, under the lock
            for entry in self.folder.iterdir():
                if entry.name.startswith(STAGING_PREFIX) and entry.is_dir() and not entry.is_symlink():
                    pid = entry.name[len(STAGING_PREFIX):].split("-")[0]
                    if pid.isdigit() and not _pid_alive(int(pid)):
                        shutil.rmtree(entry, ignore_errors=True)
            self.staging = self.folder / f"{STAGING_PREFIX}{os.getpid()}-{os.urandom(4).hex()}"
            self.staging.mkdir()
        except BaseException:
            self.__exit__()
            raise
        return self

    def _lock(self) -> None:
        path = self.folder / LOCK
        for _ in range(5):
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
            except OSError as exc:
                if exc.errno == errno.ELOOP:
                    raise OutputError(f"--out {self.label}: {LOCK} is a symbolic link; impactid does not write "
                                      "through links") from None
                raise
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise OutputError(f"--out {self.label}: another impactid run is writing this folder") from None
                raise
            try:
                same = os.path.samestat(os.fstat(fd), os.lstat(path))
            except FileNotFoundError:
                same = False
            if same:  # not a lock file the previous holder removed while we waited for it
                self._lock_fd = fd
                return
            os.close(fd)
        raise OutputError(f"--out {self.label}: another impactid run is writing this folder")

    def path(self, relative: str) -> Path:
        """Where to stage the file ``relative`` (a path inside the folder; parents are created)."""
        assert self.staging is not None
        target = (self.staging / relative).resolve()
        if not target.is_relative_to(self.staging.resolve()) or relative.startswith("."):
            raise OutputError(f"refusing to write {relative!r}: outside the output folder")
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def write_text(self, relative: str, text: str) -> None:
        """Stage a text file."""
        self.path(relative).write_text(text)

    def write_bytes(self, relative: str, data: bytes) -> None:
        """Stage a binary file."""
        self.path(relative).write_bytes(data)

    def commit(self) -> list[str]:
        """Move every staged file into place (atomically each), write the manifest, drop stale own files.

        Everything is checked before the first move: a link on the way to a file, or a file in the way
        that is not impactid's, refuses the whole commit and leaves the folder as it was.
        """
        assert self.staging is not None
        staged = sorted(p for p in self.staging.rglob("*") if p.is_file() and not p.is_symlink())
        written = [str(p.relative_to(self.staging)) for p in staged]
        old = read_manifest(self.folder)
        mine = owned(self.folder, old)
        _check_targets(self.folder, self.label, written, old, mine)
        digests = {relative: file_digest(self.staging / relative) for relative in written}
        # first a manifest that accepts the old and the new content of every file about to move
        pending = {r: sorted({d for d in (mine.get(r), digests.get(r)) if d}) for r in set(mine) | set(digests)}
        self._write_manifest({"files": dict(sorted(mine.items())), "pending": dict(sorted(pending.items()))})
        for relative in written:
            target = self.folder / relative
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(self.staging / relative, target)
        kept = {r: d for r, d in mine.items() if r in self.keep and r not in digests}
        for relative in set(mine) - set(written) - set(kept):
            target = self.folder / relative
            if link_on_the_way(self.folder, relative) is None and file_digest(target) == mine[relative]:
                target.unlink()
                _remove_empty_parents(target.parent, self.folder)
        files = {**kept, **digests}
        self._write_manifest({"files": dict(sorted(files.items()))})
        self._committed = True
        return written

    def _write_manifest(self, content: dict[str, object]) -> None:
        assert self.staging is not None
        manifest = {"written_by": "impactid", "kind": self.kind, "version": MANIFEST_VERSION, **content}
        staged_manifest = self.staging / MANIFEST
        staged_manifest.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
        os.replace(staged_manifest, self.folder / MANIFEST)  # replaces a link itself, never its target

    def __exit__(self, *exc: object) -> None:
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None
        if self._lock_fd is not None:
            lock = self.folder / LOCK
            try:
                if os.path.samestat(os.fstat(self._lock_fd), os.lstat(lock)):
                    lock.unlink()  # while still holding it: a waiting run re-checks the inode (see _lock)
            except OSError:
                pass
            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = None
        if self._created and not self._committed:
            try:
                self.folder.rmdir()  # the run created it and wrote nothing: leave no trace
            except OSError:
                pass


def _remove_empty_parents(folder: Path, root: Path) -> None:
    while folder != root and folder.is_relative_to(root) and not folder.is_symlink():
        try:
            folder.rmdir()
        except OSError:
            return
        folder = folder.parent


__all__ = ["LOCK", "MANIFEST", "Manifest", "OutputError", "OutputFolder", "check_name", "check_output_folder",
           "file_digest", "link_on_the_way", "owned", "owned_files", "read_manifest"]
