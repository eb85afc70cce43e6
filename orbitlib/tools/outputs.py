"""Output files that never destroy data: checked before any computation, written atomically, nothing unlinked.

:class:`OutputFile` is the ``--json`` target of ``python -m orbitlib analyse``:

- refused before anything is computed (:class:`~orbitlib.errors.OutputFileError`) when the name is empty, when it is
  one of the run's inputs (the system file, also through a link), a directory, a device, a FIFO or a socket, or when
  its folder is missing or cannot be written. Writability is tested by creating the temporary file the result will be
  written to (``os.access`` says yes to root on a read-only mount or an immutable file);
- a symbolic link is written *through*: its target gets the result and the link stays;
- the result goes to that temporary file in the target's folder and replaces the target only when complete
  (``os.replace``: readers see the old file or the new one, never a part);
- on failure a target that existed before the run is replaced by the error record (so no earlier success survives,
  and nothing is unlinked); a target that did not exist stays absent.

:func:`check_export_directory` applies the same rules to a directory target (``--export-feedback DIR``).
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from ..errors import OutputFileError

__all__ = ["OutputFile", "check_export_directory"]


def _kind(mode: int) -> str | None:
    """What a non-regular file is, in words (``None`` for a regular file)."""
    for test, word in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return word
    return None if stat.S_ISREG(mode) else "not a regular file"


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _temporary_beside(target: Path) -> Path:
    """A new empty temporary file in ``target``'s folder (``.name.XXXX.tmp``), for an atomic replacement."""
    fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.close(fd)
    return Path(name)


def _probe_writable(folder: Path, option: str, shown: str) -> None:
    """Create and remove a file in ``folder``: the only reliable test that it can be written."""
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".orbitlib-probe.")
    except OSError as exc:
        raise OutputFileError(f"{option} {shown}: the folder {folder} cannot be written ({exc.strerror})") from None
    os.close(fd)
    os.unlink(name)


class OutputFile:
    """One output file: :meth:`check` before computing, then :meth:`write` or :meth:`fail` (see the module).

    Parameters
    ----------
    path : str or None
        The name as given (``None``: no output; ``""`` is refused by :meth:`check`).
    inputs : tuple of path-like, optional
        The run's input files, which the output must not be.
    option : str, optional
        The option's name, for messages.
    """

    def __init__(self, path: str | None, *, inputs: tuple = (), option: str = "--json"):
        self.given = path
        self.inputs = tuple(Path(p) for p in inputs)
        self.option = option
        self.path: Path | None = None  # the file written: the link's target for a symbolic link
        self.tmp: Path | None = None
        self.existed = False

    def check(self) -> None:
        """Refuse an unsafe target and create the temporary file (see the module).

        Raises
        ------
        OutputFileError
            The target is empty, an input, not a regular file, or its folder is missing or not writable.
        """
        if self.given is None:
            return
        shown = repr(self.given) if not self.given.strip() else self.given
        if not self.given.strip():
            raise OutputFileError(f"{self.option} {shown}: empty file name; give the name of the JSON file to write")
        given = Path(self.given)
        target = Path(os.path.realpath(given))  # through symbolic links: the link stays, its target is written
        for p in self.inputs:
            if _same_file(target, p) or target == Path(os.path.realpath(p)):
                raise OutputFileError(f"{self.option} {shown}: is the system file {p} itself; give another name")
        try:
            st = os.stat(target)
        except FileNotFoundError:
            st = None
        except OSError as exc:
            raise OutputFileError(f"{self.option} {shown}: cannot be inspected ({exc.strerror})") from None
        if st is not None:
            kind = _kind(st.st_mode)
            if kind is not None:
                raise OutputFileError(f"{self.option} {shown}: is {kind}, not a regular file; give a file name")
        folder = target.parent
        if not folder.is_dir():
            raise OutputFileError(f"{self.option} {shown}: the folder {folder} does not exist")
        try:
            tmp = _temporary_beside(target)
        except OSError as exc:
            raise OutputFileError(f"{self.option} {shown}: the folder {folder} cannot be written "
                                  f"({exc.strerror})") from None
        self.path, self.tmp, self.existed = target, tmp, st is not None
        self._mode = stat.S_IMODE(st.st_mode) if st is not None else 0o666 & ~_umask()

    def write(self, text: str) -> None:
        """Write ``text`` to the temporary file and move it onto the target.

        Parameters
        ----------
        text : str
            The complete content.
        """
        if self.path is None:
            return
        if self.tmp is None:  # a second write (an error record after a result): a new temporary file
            self.tmp = _temporary_beside(self.path)
        try:
            with open(self.tmp, "w", encoding="utf-8") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(self.tmp, self._mode)
            os.replace(self.tmp, self.path)
            self.tmp = None
        finally:
            self.discard()

    def fail(self, record: str | None) -> None:
        """After a failure: replace a target that existed before the run by ``record``, else write nothing.

        Parameters
        ----------
        record : str or None
            The error record (JSON text); ``None`` when there is none.
        """
        if self.path is None:
            return
        if record is not None and self.existed:
            try:
                self.write(record)
            except OSError:
                pass
        self.discard()

    def discard(self) -> None:
        """Remove the temporary file, if any (the target is left as it is)."""
        if self.tmp is not None:
            try:
                self.tmp.unlink()
            except OSError:
                pass
            self.tmp = None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_export_directory(path: str | None, *, inputs: tuple = (), option: str = "--export-feedback",
                           names: tuple = ()) -> Path | None:
    """Refuse an unsafe directory target before computing: empty, an existing non-directory, a missing parent, an
    unwritable place, or a directory where one of ``names`` would overwrite an input.

    Parameters
    ----------
    path : str or None
        The directory as given (``None``: no export).
    inputs : tuple of path-like, optional
        The run's input files.
    option : str, optional
        The option's name, for messages.
    names : tuple of str, optional
        The file names the export will write in the directory.

    Returns
    -------
    pathlib.Path or None
        The directory (created later by the export).

    Raises
    ------
    OutputFileError
        The target is unsafe (the message says why).
    """
    if path is None:
        return None
    if not path.strip():
        raise OutputFileError(f"{option} {path!r}: empty directory name")
    target = Path(os.path.realpath(path))
    if target.exists():
        kind = _kind(os.stat(target).st_mode)
        if kind != "a directory":
            raise OutputFileError(f"{option} {path}: is {kind or 'a regular file'}, not a directory; give a folder")
        for p in inputs:
            if any(_same_file(target / name, p) for name in names):
                raise OutputFileError(f"{option} {path}: the export would overwrite the system file {p}")
        _probe_writable(target, option, path)
    else:
        parent = target.parent
        if not parent.is_dir():
            raise OutputFileError(f"{option} {path}: its parent folder {parent} does not exist")
        _probe_writable(parent, option, path)
    return target
