"""One writer for every output folder: nothing of the user's taken, nothing half-written.

Every command and every ``write_*`` function of the package writes its files through an
:class:`OutputFolder`:

- the files are written into a temporary folder beside the target (``.<name>.<random>.tmp``)
  and moved into place only when all of them are complete, so an interruption (Ctrl-C) or a
  full disk leaves the target as it was and no temporary folder behind;
- the folder gets a manifest, :data:`MANIFEST_NAME`, listing every file this program wrote
  there (name, size, SHA-256);
- replacing earlier outputs needs ``force`` (``--force`` on the command line), and replaces only
  files the manifest lists, unchanged since they were written; any other file in the target
  stops the writer, naming it, before anything is written.

:func:`check_output_folder` makes the same checks without writing, so that a command refuses a
bad ``--out`` before its computation.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path
from types import TracebackType

import imututorial
from imututorial.errors import ConfigurationError
from imututorial.io.files import current_umask

__all__ = ["MANIFEST_NAME", "OutputFolder", "check_output_folder", "read_manifest"]

#: The name of an output folder's manifest, which lists the files imututorial wrote there.
MANIFEST_NAME = "imututorial-manifest.json"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_manifest(folder: str | Path) -> dict[str, dict]:
    """The files the manifest of ``folder`` lists: name → ``{"size": int, "sha256": str}``.

    An absent manifest lists nothing; an unreadable one is an error (it cannot vouch for any
    file).
    """
    path = Path(folder) / MANIFEST_NAME
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return {
            str(f["name"]): {"size": int(f["size"]), "sha256": str(f["sha256"])}
            for f in data["files"]
        }
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigurationError(
            f"{path}: not a readable manifest of imututorial ({exc}); move the folder away or "
            "choose another output folder"
        ) from exc


def _foreign(out: Path, listed: dict[str, dict]) -> list[str]:
    """The entries of ``out`` that are not files imututorial wrote there, unchanged."""
    foreign = []
    for entry in sorted(out.iterdir(), key=lambda p: p.name):
        if entry.name == MANIFEST_NAME:
            continue
        meta = listed.get(entry.name)
        if meta is None or entry.is_symlink() or not entry.is_file():
            foreign.append(entry.name)
        elif entry.stat().st_size != meta["size"] or _sha256(entry) != meta["sha256"]:
            foreign.append(f"{entry.name} (changed since imututorial wrote it)")
    return foreign


def _probe_writable(folder: Path) -> None:
    """Fail unless a folder can be created in ``folder`` (the real test, also for root)."""
    try:
        probe = tempfile.mkdtemp(prefix=".imututorial-probe.", dir=folder)
    except OSError as exc:
        raise ConfigurationError(
            f"{folder}: cannot write there ({exc.strerror or exc}); choose another output folder"
        ) from exc
    os.rmdir(probe)


def check_output_folder(
    out: str | Path, *, force: bool = False, force_hint: str = "force=True"
) -> Path:
    """Check that ``out`` can take a writer's outputs, without writing anything.

    ``out`` may be missing (it is created, with its parents), an empty folder, or, with
    ``force``, a folder holding only files its manifest lists (earlier outputs, unchanged).

    Parameters
    ----------
    out : str or pathlib.Path
        The output folder.
    force : bool
        Whether earlier outputs of imututorial in ``out`` may be replaced.
    force_hint : str
        How the message names ``force`` (``"--force"`` on the command line).

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    imututorial.errors.ConfigurationError
        ``out`` (or a folder above it) is a file, ``out`` holds a file imututorial did not write
        (named in the message), holds earlier outputs and not ``force``, or cannot be written.
    """
    out = Path(out)
    for p in (out, *out.parents):
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                what = "is a file" if p == out else f"is inside {p}, which is a file"
                raise ConfigurationError(
                    f"{out} {what}: the outputs are written into a folder (give a folder that "
                    "does not exist yet, or an empty one)"
                )
            break
    if out.is_dir():
        foreign = _foreign(out, read_manifest(out))
        if foreign:
            more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
            raise ConfigurationError(
                f"{out / foreign[0]}{more}: not written by imututorial (not in "
                f"{MANIFEST_NAME}); the outputs go into a folder of their own: move it away or "
                "choose another output folder"
            )
        if not force and any(p.name != MANIFEST_NAME for p in out.iterdir()):
            raise ConfigurationError(
                f"{out} holds the outputs of an earlier run: pass {force_hint} to replace them, "
                "or choose another output folder"
            )
        _probe_writable(out)
    parent = Path(os.path.abspath(out)).parent  # where the staging folder goes
    _probe_writable(next(p for p in (parent, *parent.parents) if p.is_dir()))
    return out


@contextlib.contextmanager
def _sigint_deferred():
    """Hold a Ctrl-C back until the block ends (a few renames), where the OS allows it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    try:
        previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    except ValueError:  # not the main interpreter
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            raise KeyboardInterrupt


class OutputFolder:
    """A context manager that writes files into ``out`` all at once (module docstring).

    Inside the ``with`` block, write every file into ``staging`` (``folder.file(name)``
    gives the path for a writer that takes one, :meth:`write_bytes` and :meth:`write_text`
    write directly). When the block ends without an exception, the files move into ``out``
    with a new manifest; earlier outputs the new set does not hold are removed. When it
    ends with one (Ctrl-C, a full disk, a bug), the staging folder is removed and ``out`` is
    as it was.

    Parameters
    ----------
    out : str or pathlib.Path
        The output folder, checked as by :func:`check_output_folder` on entering the block.
    force : bool
        Whether earlier outputs of imututorial in ``out`` may be replaced.
    force_hint : str
        How a message names ``force``.

    Examples
    --------
    >>> with OutputFolder("results", force=True) as folder:  # doctest: +SKIP
    ...     folder.write_text("table.csv", "a,b\\n1,2\\n")
    >>> folder.written  # doctest: +SKIP
    [PosixPath('results/table.csv')]
    """

    def __init__(
        self, out: str | Path, *, force: bool = False, force_hint: str = "force=True"
    ) -> None:
        self.out = Path(out)
        self._target = Path(os.path.abspath(self.out))  # "." has a name and a parent this way
        self.force = force
        self.force_hint = force_hint
        self.staging: Path | None = None
        self._names: list[str] = []
        self._created: list[Path] = []

    def __enter__(self) -> OutputFolder:
        check_output_folder(self.out, force=self.force, force_hint=self.force_hint)
        for p in reversed([self._target.parent, *self._target.parent.parents]):
            if not p.exists():
                p.mkdir()
                self._created.append(p)
        try:
            self.staging = Path(
                tempfile.mkdtemp(
                    prefix=f".{self._target.name}.", suffix=".tmp", dir=self._target.parent
                )
            )
            os.chmod(self.staging, 0o777 & ~current_umask())
        except BaseException:
            self._remove_created()
            raise
        return self

    def file(self, name: str) -> Path:
        """The staging path of the output file ``name`` (a plain file name), for a writer."""
        if self.staging is None:
            raise RuntimeError("OutputFolder.file: use it inside the with block")
        if Path(name).name != name or name in ("", ".", "..", MANIFEST_NAME):
            raise ValueError(f"OutputFolder.file: {name!r} is not a plain output file name")
        if name not in self._names:
            self._names.append(name)
        return self.staging / name

    def write_bytes(self, name: str, data: bytes) -> Path:
        """Write ``data`` as the output file ``name``; the path it will have in ``out``."""
        self.file(name).write_bytes(data)
        return self.out / name

    def write_text(self, name: str, text: str) -> Path:
        """Write ``text`` (UTF-8) as the output file ``name``; the path it will have in ``out``."""
        return self.write_bytes(name, text.encode("utf-8"))

    @property
    def written(self) -> list[Path]:
        """The files written, as paths in ``out``, in the order they were first named."""
        return [self.out / n for n in self._names]

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        staging = self.staging
        if staging is None:
            return
        try:
            if exc_type is None:
                self._commit(staging)
        except BaseException as failure:
            self._discard(staging)
            if isinstance(failure, OSError):
                raise self._explained(failure) from failure
            raise
        if exc_type is not None:
            self._discard(staging)
            if isinstance(exc, OSError):
                raise self._explained(exc) from exc

    def _explained(self, exc: OSError) -> OSError:
        return OSError(
            exc.errno,
            f"{exc.strerror or exc} while writing the outputs; nothing was written there "
            "(its earlier contents are as they were)",
            str(self.out),
        )

    def _discard(self, staging: Path) -> None:
        shutil.rmtree(staging, ignore_errors=True)
        self._remove_created()

    def _remove_created(self) -> None:
        for p in reversed(self._created):
            with contextlib.suppress(OSError):
                p.rmdir()  # only while still empty
        self._created = []

    def _commit(self, staging: Path) -> None:
        self._names = [n for n in self._names if (staging / n).is_file()]
        extra = sorted(p.name for p in staging.iterdir() if p.name not in self._names)
        self._names += extra  # a writer's own files (e.g. beside one it was given)
        files = [
            {"name": n, "size": (staging / n).stat().st_size, "sha256": _sha256(staging / n)}
            for n in self._names
        ]
        manifest = {"written_by": f"imututorial {imututorial.__version__}", "files": files}
        (staging / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n", "utf-8")
        check_output_folder(self.out, force=self.force, force_hint=self.force_hint)
        with _sigint_deferred():
            target = self._target
            if not target.exists():
                os.rename(staging, target)
                self.staging = None
                self._created = []
                return
            old = read_manifest(target)
            for n in self._names:
                os.replace(staging / n, target / n)
            for n in sorted(set(old) - set(self._names)):
                (target / n).unlink(missing_ok=True)
            os.replace(staging / MANIFEST_NAME, target / MANIFEST_NAME)
            os.rmdir(staging)
            self.staging = None
            self._created = []
