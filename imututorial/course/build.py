"""``build``: a course folder in nbgrader's layout, from the chapters' exercises and a roster.

The folder ``OUT``::

    nbgrader_config.py            the course's nbgrader settings (the cell timeout, the stub)
    points.csv                    the points per exercise
    source/CHAPTER/CHAPTER.ipynb  the instructor's notebooks: solutions and hidden tests
    release/CHAPTER/CHAPTER.ipynb what nbgrader releases to everyone (id to fill in)
    solutions/CHAPTER.ipynb       the solutions, without hidden tests
    students/ID/CHAPTER/CHAPTER.ipynb  each student's own copy (with ``--roster``)
    submitted/                    where the submissions go, ``submitted/ID/CHAPTER/CHAPTER.ipynb``
    gradebook.db                  nbgrader's database of the assignments
"""

from __future__ import annotations

import contextlib
import csv
import os
import re
import shutil
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

import imututorial
from imututorial.course.catalog import CHAPTERS, POINTS_CSV
from imututorial.course.notebooks import solutions_notebook, source_notebook, student_notebook
from imututorial.errors import (
    ConfigurationError,
    DataFormatError,
    DataNotFoundError,
    ImututorialError,
)

__all__ = [
    "CONFIG",
    "alembic_head",
    "build",
    "nbgrader_api",
    "nbgrader_session",
    "read_roster",
    "require_nbgrader",
]

#: ``nbgrader_config.py`` of a course folder (``{timeout}``: seconds per cell when graded).
#:
#: :meta hide-value:
CONFIG = """\
# nbgrader settings of the course built by `imututorial course build`
c = get_config()  # noqa: F821
c.CourseDirectory.course_id = "imututorial"
c.ClearSolutions.code_stub = {{"python": "# your answer here"}}
c.Execute.timeout = {timeout}
"""

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def read_roster(path: str | Path) -> list[str]:
    """The student ids of a roster CSV (a column ``id``; other columns are ignored).

    Parameters
    ----------
    path : str or Path
        The roster.

    Returns
    -------
    list of str
        The ids, in the file's order.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"{path}: no such roster file (a CSV with a column 'id')")
    with path.open(newline="", encoding="utf-8-sig") as f:
        reader = csv.DictReader(f)
        if "id" not in (reader.fieldnames or []):
            raise DataFormatError(path, None, f"expected a column 'id', got {reader.fieldnames}")
        ids = []
        for line, row in enumerate(reader, start=2):
            sid = (row["id"] or "").strip()
            if not _ID.match(sid):
                raise DataFormatError(
                    path,
                    None,
                    f"line {line}, column id: expected letters, digits, '.', '_' or '-' "
                    f"(a folder name), got {sid!r}",
                )
            if sid in ids:
                raise DataFormatError(path, None, f"line {line}, column id: {sid!r} appears twice")
            ids.append(sid)
    if not ids:
        raise DataFormatError(path, None, "the roster lists no student")
    return ids


def alembic_head() -> str:
    """The head revision of nbgrader's gradebook schema, read in-process.

    nbgrader asks for it by running the ``alembic`` command in a subprocess each time it
    creates a gradebook (seconds on a loaded machine); this reads the same migration scripts
    (``tests/course`` checks that the two agree).

    Returns
    -------
    str
        The revision id that nbgrader writes into a new gradebook.
    """
    import nbgrader
    from alembic.config import Config as AlembicConfig
    from alembic.script import ScriptDirectory

    config = AlembicConfig()
    config.set_main_option("script_location", str(Path(nbgrader.__file__).parent / "alembic"))
    return ScriptDirectory.from_config(config).get_current_head()


@contextlib.contextmanager
def nbgrader_session() -> Iterator[None]:
    """Inside: nbgrader set up to run here, whatever the environment; all restored after.

    This Python's scripts come first on ``PATH`` (nbgrader calls the ``alembic`` script of its
    environment by name, and a virtual environment's Python run by its path leaves its ``bin``
    off ``PATH``), this package first on ``PYTHONPATH`` (the kernels that run the notebooks
    import the same ``imututorial`` as the command, whatever the working folder), and a new
    gradebook's schema revision is read in-process (:func:`alembic_head`).
    """
    import nbgrader.api

    before = {k: os.environ.get(k) for k in ("PATH", "PYTHONPATH")}
    package_root = str(Path(imututorial.__file__).resolve().parents[1])
    for key, first in (("PATH", str(Path(sys.executable).parent)), ("PYTHONPATH", package_root)):
        os.environ[key] = os.pathsep.join([first, *filter(None, [before[key]])])
    subprocess_head = nbgrader.api.get_alembic_version
    nbgrader.api.get_alembic_version = alembic_head
    try:
        yield
    finally:
        nbgrader.api.get_alembic_version = subprocess_head
        for key, value in before.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def require_nbgrader() -> None:
    """Raise one clear error, before any work, when nbgrader is not installed."""
    try:
        import nbgrader.apps  # noqa: F401
    except ImportError as exc:
        raise ImututorialError(
            f"the course kit needs nbgrader ({exc}): install the project's environment.lock, "
            "or pip install 'nbgrader>=0.9,<0.10'"
        ) from None


def nbgrader_api(root: Path, timeout: int):
    """An nbgrader API on the course folder ``root``, quiet, with ``timeout`` s per cell.

    Parameters
    ----------
    root : Path
        The course folder.
    timeout : int
        Seconds a cell may run when graded before it is interrupted.

    Returns
    -------
    nbgrader.apps.NbGraderAPI
        The API.
    """
    require_nbgrader()
    from nbgrader.apps import NbGraderAPI
    from nbgrader.coursedir import CourseDirectory
    from traitlets.config import Config

    config = Config()
    config.CourseDirectory.root = str(root)
    config.CourseDirectory.course_id = "imututorial"
    config.ClearSolutions.code_stub = {"python": "# your answer here"}
    config.Execute.timeout = int(timeout)
    # nbgrader's own default for Python kernels, and the kernels' start-up warnings kept off
    # the grader's output
    config.Execute.extra_arguments = [
        "--HistoryManager.hist_file=:memory:",
        "--IPKernelApp.log_level=ERROR",
    ]
    config.NbGraderAPI.log_level = "ERROR"
    return NbGraderAPI(coursedir=CourseDirectory(config=config), config=config)


def _chapters(chapters: Sequence[str] | None) -> list[str]:
    if not chapters:
        return list(CHAPTERS)
    unknown = [c for c in chapters if c not in CHAPTERS]
    if unknown:
        raise ConfigurationError(
            f"--chapters: expected some of {', '.join(CHAPTERS)}, got {', '.join(unknown)}"
        )
    return list(chapters)


def build(
    out: str | Path,
    roster: str | Path | None = None,
    chapters: Sequence[str] | None = None,
    timeout: int = 60,
) -> dict[str, list[Path]]:
    """Write the course folder ``out`` (see the module's docstring).

    Parameters
    ----------
    out : str or Path
        A folder that does not exist yet, or an empty one.
    roster : str or Path, optional
        A CSV with a column ``id``: each student gets a copy with their parameters.
    chapters : sequence of str, optional
        Which chapters (default: all of :data:`imututorial.course.catalog.CHAPTERS`).
    timeout : int
        Seconds per cell when graded, written into ``nbgrader_config.py``.

    Returns
    -------
    dict
        ``"source"``, ``"release"``, ``"solutions"``, ``"students"``: the notebooks written.
    """
    out = Path(out)
    names = _chapters(chapters)
    students = read_roster(roster) if roster is not None else []
    if timeout <= 0:
        raise ConfigurationError(f"--timeout: expected a positive number of seconds, got {timeout}")
    require_nbgrader()
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigurationError(
            f"{out}: expected a folder that does not exist yet or is empty (a course is never "
            "written over another)"
        )
    written: dict[str, list[Path]] = {"source": [], "release": [], "solutions": [], "students": []}
    out.mkdir(parents=True, exist_ok=True)
    (out / "nbgrader_config.py").write_text(CONFIG.format(timeout=timeout), encoding="utf-8")
    shutil.copyfile(POINTS_CSV, out / "points.csv")
    (out / "submitted").mkdir()
    with nbgrader_session():
        _write_chapters(out, names, students, timeout, written)
    return written


def _write_chapters(out: Path, names, students, timeout: int, written: dict) -> None:
    nbformat = _nbformat()
    api = nbgrader_api(out, timeout)
    for chapter in names:
        src = out / "source" / chapter / f"{chapter}.ipynb"
        src.parent.mkdir(parents=True)
        nbformat.write(source_notebook(chapter), src)
        written["source"].append(src)
        result = api.generate_assignment(chapter, force=True, create=True)
        release = out / "release" / chapter / f"{chapter}.ipynb"
        if not result["success"] or not release.is_file():
            raise ConfigurationError(f"{src}: nbgrader could not release it: {result.get('error')}")
        written["release"].append(release)
        sol = out / "solutions" / f"{chapter}.ipynb"
        sol.parent.mkdir(exist_ok=True)
        nbformat.write(solutions_notebook(chapter), sol)
        written["solutions"].append(sol)
        released = nbformat.read(release, as_version=4)
        for sid in students:
            path = out / "students" / sid / chapter / f"{chapter}.ipynb"
            path.parent.mkdir(parents=True)
            nbformat.write(student_notebook(released, chapter, sid), path)
            written["students"].append(path)


def _nbformat():
    import nbformat

    return nbformat
