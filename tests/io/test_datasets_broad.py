"""Tests of BROAD in imututorial.io.datasets: registry, loopback mirror, --from-dir, the look-up.

The mirror is a real HTTP server on 127.0.0.1 serving the dataset's real files (from the
reference copy ``../shared/datasets/broad``, laid out like the repository) and damaged
versions of them; tests that need the real files skip with a reason when the copy is absent.
"""

from __future__ import annotations

import csv
import re
import warnings
from pathlib import Path

import pytest

from imututorial.cli import main
from imututorial.errors import (
    ConfigurationError,
    DataNotFoundError,
    DownloadError,
    VerificationError,
)
from imututorial.io import datasets
from imututorial.io.datasets import BROAD_FILES, broad_names, fetch, find, import_from_dir
from imututorial.pipelines import broad
from tests.conftest import ROOT
from tests.io.test_datasets import Server, _publish, server  # noqa: F401  (the loopback server fixture)

SHARED_BROAD = ROOT.parent / "shared" / "datasets" / "broad"
needs_broad = pytest.mark.skipif(
    not (SHARED_BROAD / "registry.csv").is_file(),
    reason=f"the reference copy of BROAD is not available at {SHARED_BROAD}",
)

TRIAL02 = "data_hdf5/02_undisturbed_slow_rotation_B.hdf5"
GROUPS = "data_hdf5/trials.json"
LICENCE = "LICENSE_CC-BY-4.0.txt"
MADGWICK = "published_results/results_madgwick_average_rmse.json"
SMALL = [LICENCE, GROUPS, MADGWICK]


@pytest.fixture(autouse=True)
def _no_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test starts with the reference fallback off (tests switch it on explicitly)."""
    monkeypatch.setenv("IMUTUTORIAL_REFERENCE_DATA", "")
    monkeypatch.delenv("IMUTUTORIAL_DATA", raising=False)


def _real(name: str) -> bytes:
    return (SHARED_BROAD / name).read_bytes()


def _mirror(server: Server, names: list[str]) -> None:  # noqa: F811
    """Publish the real files of ``names`` at their repository paths."""
    for name in names:
        _publish(server.root, BROAD_FILES[name].path, _real(name))


# --------------------------------------------------------------------------------------------
# the registry


def test_registry_has_every_file_of_broad() -> None:
    roles = [e.role for e in BROAD_FILES.values()]
    assert roles.count("trial-hdf5") == 39 and roles.count("trial-mat") == 39
    assert roles.count("groups") == 2 and roles.count("licence") == 1
    assert roles.count("published") == 3
    for name, entry in BROAD_FILES.items():
        assert name == entry.name and re.fullmatch(r"[0-9a-f]{40}", entry.git_sha1)
    assert BROAD_FILES[LICENCE].path == "LICENSE"
    assert BROAD_FILES[MADGWICK].path == "example_code/out/results_madgwick_average_rmse.json"
    assert datasets.BROAD.base_url == (
        "https://raw.githubusercontent.com/dlaidig/broad/7e2f8189bb4a3ac91eae32c69b6bc87f08a6e2ad/"
    )


@needs_broad
def test_registry_equals_the_reference_registry_csv() -> None:
    with (SHARED_BROAD / "registry.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    by_path = {e.path: e for e in BROAD_FILES.values()}
    data_rows = [r for r in rows if not r["path"].startswith("example_code/")]
    assert len(data_rows) == 81
    for row in data_rows:
        entry = by_path[row["path"]]
        assert entry.git_sha1 == row["git_blob_sha1"], row["path"]
        assert entry.size == (None if row["size"] == "-" else int(row["size"])), row["path"]


def test_broad_names_selects_trials_and_metadata() -> None:
    names = broad_names()
    assert names[:2] == [LICENCE, GROUPS]
    assert MADGWICK in names
    trials = [n for n in names if BROAD_FILES[n].role.startswith("trial-")]
    assert [int(Path(n).name[:2]) for n in trials] == list(datasets.BROAD_BOOK_TRIALS)
    assert all(n.startswith("data_hdf5/") for n in trials)
    both = broad_names([2, "07"], formats=("hdf5", "mat"))
    assert both[-4:] == [
        TRIAL02,
        "data_mat/02_undisturbed_slow_rotation_B.mat",
        "data_hdf5/07_undisturbed_fast_rotation_B.hdf5",
        "data_mat/07_undisturbed_fast_rotation_B.mat",
    ]
    assert "data_mat/trials.json" in both
    assert broad_names(["02_undisturbed_slow_rotation_B"])[-1] == TRIAL02
    assert len(broad_names(None)) == 5 + 39
    with pytest.raises(ConfigurationError, match="unknown BROAD trial"):
        broad_names([40])
    with pytest.raises(ConfigurationError, match="formats"):
        broad_names([2], formats=("csv",))


def test_book_trials_are_what_the_chapters_use() -> None:
    """BOOK_NEEDS names the trials of each chapter; BROAD_BOOK_TRIALS is their union."""
    union = sorted({t for need in datasets.BOOK_NEEDS if need.trials for t in need.trials})
    assert tuple(union) == datasets.BROAD_BOOK_TRIALS
    needed = {need.trials for need in datasets.BOOK_NEEDS if need.name == "broad"}
    found = set()
    for chapter in ROOT.glob("book/*.md"):
        text = chapter.read_text()
        assert 'shared" / "datasets' not in text, f"{chapter.name} builds a path to ../shared"
        for match in re.finditer(r"^BROAD_TRIALS = (\([0-9, ]+\))$", text, flags=re.M):
            found.add(tuple(int(t) for t in re.findall(r"\d+", match.group(1))))
    assert found == needed


# --------------------------------------------------------------------------------------------
# the loopback mirror: good, corrupt, truncated, missing


@needs_broad
def test_fetch_from_mirror_good(server: Server, tmp_path: Path) -> None:  # noqa: F811
    _mirror(server, [*SMALL, TRIAL02])
    cache = tmp_path / "cache"
    report = fetch(
        [*SMALL, TRIAL02], dataset="broad", cache=cache, base_url=server.base_url, progress=False
    )
    root = cache / "broad"
    assert report.root == root
    assert report.downloaded == [*SMALL, TRIAL02]
    for name in [*SMALL, TRIAL02]:
        assert (root / name).read_bytes() == _real(name)
        assert server.count(BROAD_FILES[name].path) == 1
    notice = (root / datasets.NOTICE_FILE).read_text()
    assert "CC BY 4.0" in notice and "doi:10.3390/data6070072" in notice
    assert "Laidig, Caruso, Cereatti, Seel" in notice and datasets.BROAD_COMMIT in notice
    # BROAD's own layout below the root: the reader works on it
    assert [p.name for p in broad.list_trials(root)] == [Path(TRIAL02).name]
    assert len(broad.trial_groups(root)) == 39
    assert find("broad", trials=[2], cache=cache) == root
    again = fetch([TRIAL02], dataset="broad", cache=cache, base_url=server.base_url)
    assert again.cached == [TRIAL02] and server.count(BROAD_FILES[TRIAL02].path) == 1


@needs_broad
@pytest.mark.parametrize("damage", ["corrupt", "truncated"])
def test_fetch_from_mirror_rejects_damaged_file(
    server: Server,  # noqa: F811
    tmp_path: Path,
    damage: str,
) -> None:
    data = bytearray(_real(TRIAL02))
    if damage == "corrupt":
        data[len(data) // 2] ^= 0xFF
    else:
        data = data[: len(data) // 3]
    _publish(server.root, TRIAL02, bytes(data))
    cache = tmp_path / "cache"
    with pytest.raises(VerificationError, match="02_undisturbed_slow_rotation_B") as info:
        fetch([TRIAL02], dataset="broad", cache=cache, base_url=server.base_url, progress=False)
    entry = BROAD_FILES[TRIAL02]
    assert entry.git_sha1 in str(info.value) or str(entry.size) in str(info.value)
    hdf5 = cache / "broad" / "data_hdf5"
    assert sorted(p.name for p in hdf5.iterdir()) == []  # no file, no leftover .part
    assert server.count(entry.path) == 1  # a file that arrived damaged is not retried
    assert find("broad", cache=cache) is None


@needs_broad
def test_fetch_from_mirror_missing_file(server: Server, tmp_path: Path) -> None:  # noqa: F811
    with pytest.raises(DownloadError, match="HTTP 404"):
        fetch(
            [GROUPS],
            dataset="broad",
            cache=tmp_path / "cache",
            base_url=server.base_url,
            retries=1,
            retry_wait=0,
            progress=False,
        )
    assert not (tmp_path / "cache" / "broad" / GROUPS).exists()
    assert not (tmp_path / "cache" / "broad" / datasets.NOTICE_FILE).exists()  # no data, no notice


def test_cli_fetch_plan() -> None:
    from imututorial.cli import build_parser
    from imututorial.cli.fetch import _fetch_plan

    def plan(*argv: str):
        return _fetch_plan(build_parser().parse_args(["fetch", *argv]))

    assert plan() == [("recordings", None)]
    assert plan("UpS1.mat") == [("recordings", ["UpS1.mat"])]
    assert plan("broad") == [("broad", broad_names())]
    assert plan("--all") == [("recordings", None), ("broad", broad_names())]
    ((key, names),) = plan("broad", "--all-trials", "--format", "both")
    assert key == "broad" and len(names) == 6 + 2 * 39
    assert plan("broad", "--from-dir", "x") == [("broad", None)]  # every file the folder has
    assert plan("broad", "--trials", "3", "--from-dir", "x") == [("broad", broad_names([3]))]
    with pytest.raises(ConfigurationError, match="one data set at a time"):
        plan("--all", "--mirror", "http://127.0.0.1:1/")
    with pytest.raises(ConfigurationError, match="exclude each other"):
        plan("broad", "--trials", "2", "--all-trials")


@needs_broad
def test_wrong_file_in_cache_is_moved_aside_not_deleted(
    server: Server,  # noqa: F811
    tmp_path: Path,
) -> None:
    _mirror(server, [GROUPS])
    cache = tmp_path / "cache"
    mine = cache / "broad" / GROUPS
    mine.parent.mkdir(parents=True)
    mine.write_text('{"my": "edits"}')
    assert find("broad", cache=cache) is None  # a damaged file is never used
    with pytest.warns(UserWarning, match="kept as"):
        report = fetch([GROUPS], dataset="broad", cache=cache, base_url=server.base_url)
    aside = report.moved_aside[GROUPS]
    assert aside.parent == mine.parent and aside.name.startswith("trials.json.corrupt-")
    assert aside.read_text() == '{"my": "edits"}'
    assert mine.read_bytes() == _real(GROUPS)


@needs_broad
def test_cli_fetch_broad_prints_licence_and_citation(
    server: Server,  # noqa: F811
    tmp_path: Path,
    capsys,
) -> None:
    names = broad_names([2])
    _mirror(server, names)
    cache = tmp_path / "cache"
    argv = ["fetch", "broad", "--trials", "2", "--mirror", server.base_url, "--cache", str(cache)]
    assert main([*argv, "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "CC BY 4.0" in out and "Data 6(7):72, 2021, doi:10.3390/data6070072" in out
    assert f"{TRIAL02}: downloaded, verified" in out
    assert sorted(p.name for p in (cache / "broad" / "data_hdf5").iterdir()) == [
        Path(TRIAL02).name,
        "trials.json",
    ]
    assert (cache / "broad" / datasets.NOTICE_FILE).is_file()
    # a bad selection is one line, status 2
    assert main(["fetch", "--trials", "2", "--cache", str(cache)]) == 2
    assert "apply to 'broad'" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# --from-dir on the reference copy, and the look-up order


@pytest.fixture(scope="module")
def broad_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache populated by ``imututorial fetch broad --from-dir ../shared/datasets/broad``."""
    if not (SHARED_BROAD / "registry.csv").is_file():
        pytest.skip(f"the reference copy of BROAD is not available at {SHARED_BROAD}")
    cache = tmp_path_factory.mktemp("broad-cache")
    code = main(["fetch", "broad", "--from-dir", str(SHARED_BROAD), "--cache", str(cache)])
    assert code == 0
    return cache


def test_from_dir_imports_and_verifies_the_30_trials(broad_cache: Path) -> None:
    root = broad_cache / "broad"
    trials = broad.list_trials(root)
    assert len(trials) == 30
    assert sum(p.suffix == ".hdf5" for p in trials) == 22
    for path in [*trials, root / GROUPS, root / "data_mat/trials.json", root / LICENCE]:
        name = path.relative_to(root).as_posix()
        assert datasets.git_blob_sha1(path) == BROAD_FILES[name].git_sha1, name
    assert len(broad.published_results(root)) == 2 * 30
    assert (root / datasets.NOTICE_FILE).is_file()
    again = import_from_dir(SHARED_BROAD, cache=broad_cache, dataset="broad")
    assert len(again.cached) == 36 and again.downloaded == [] and len(again.missing) == 48


def test_from_dir_rejects_a_damaged_copy(tmp_path: Path) -> None:
    copy = tmp_path / "copy" / "data_hdf5"
    copy.mkdir(parents=True)
    (copy / "trials.json").write_text("{}")
    with pytest.raises(VerificationError, match=r"trials\.json"):
        import_from_dir(tmp_path / "copy", cache=tmp_path / "cache", dataset="broad")
    assert not (tmp_path / "cache" / "broad" / GROUPS).exists()


def _reference_copy(where: Path, names: list[str]) -> Path:
    """A small reference folder laid out like ``../shared`` (links to the real files)."""
    root = where / "datasets" / "broad"
    for name in names:
        target = root / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.symlink_to(SHARED_BROAD / name)
    return root


@needs_broad
def test_lookup_order_cache_then_reference_then_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    reference = _reference_copy(tmp_path / "shared", [GROUPS, TRIAL02])
    cache = tmp_path / "cache"
    # nothing anywhere: a clear message naming the command
    assert find("broad", trials=[2], cache=cache) is None
    message = datasets.explain_missing("broad", trials=[2], cache=cache)
    assert "run `imututorial fetch broad`" in message
    # the cache folder as the working folder sees it: relative inside it, else absolute (never
    # a form that depends on where the checkout and the temporary folder sit)
    monkeypatch.chdir(tmp_path)
    message = datasets.explain_missing("broad", trials=[2], cache=cache)
    assert "in the cache (cache/broad)" in message
    monkeypatch.chdir(reference)
    message = datasets.explain_missing("broad", trials=[2], cache=cache)
    assert f"in the cache ({(cache / 'broad').as_posix()})" in message
    with pytest.raises(DataNotFoundError, match="imututorial fetch broad"):
        find("broad", trials=[2], cache=cache, required=True)
    # the reference copy, through the override variable (a copy of ../shared or BROAD itself)
    monkeypatch.setenv("IMUTUTORIAL_REFERENCE_DATA", str(tmp_path / "shared"))
    assert find("broad", trials=[2], cache=cache) == reference
    monkeypatch.setenv("IMUTUTORIAL_REFERENCE_DATA", str(reference))
    assert find("broad", trials=[2], cache=cache) == reference
    assert find("broad", trials=[7], cache=cache) is None  # trial 7 is in neither
    assert "run `imututorial fetch broad`" in datasets.explain_missing("broad", trials=[7])
    assert "fetch broad --trials 13`" in datasets.explain_missing("broad", trials=[13])
    # the cache comes first once it holds the trials
    import_from_dir(SHARED_BROAD, [GROUPS, TRIAL02], cache=cache, dataset="broad")
    assert find("broad", trials=[2], cache=cache) == cache / "broad"
    monkeypatch.setenv("IMUTUTORIAL_DATA", str(cache))
    assert find("broad", trials=[2]) == cache / "broad"
    # a damaged file in the cache sends the look-up on to the reference copy
    (cache / "broad" / TRIAL02).write_bytes(b"damaged")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert find("broad", trials=[2]) == reference
    monkeypatch.setenv("IMUTUTORIAL_REFERENCE_DATA", "")
    with pytest.raises(DataNotFoundError, match="does not match the registry"):
        find("broad", trials=[2], required=True)


def test_default_reference_is_beside_the_checkout(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("IMUTUTORIAL_REFERENCE_DATA")
    expected = [ROOT.parent / "shared" / "datasets" / "broad"]
    assert datasets.reference_data_dirs("broad") == [p for p in expected if p.is_dir()]
    recordings = [ROOT.parent / "shared" / "data"]
    assert datasets.reference_data_dirs() == [p for p in recordings if p.is_dir()]


def test_cli_check_says_which_sections_are_skipped(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("IMUTUTORIAL_DATA", str(tmp_path / "empty"))
    assert main(["fetch", "--check"]) == 1
    out = capsys.readouterr().out
    assert "MISSING BROAD trials 2, 7, 16, 30" in out
    assert "these sections of the book will be skipped: Method 1: On BROAD" in out
    assert "run `imututorial fetch broad`" in out


# --------------------------------------------------------------------------------------------
# a clone with no ../shared and a populated cache runs its BROAD section


@pytest.mark.notebooks
def test_chapter_runs_broad_section_from_the_cache(broad_cache: Path) -> None:
    """The method 3 chapter with BROAD in a cache and no reference copy. When the default
    cache holds the chapter's trials (in ``make test``: filled by ``make data-from-shared``,
    the same ``fetch broad --from-dir`` as ``broad_cache``), a fresh build of the book has
    executed the chapter in exactly that situation (the look-up reads the cache first; the
    strict build of ``make test`` also switches the reference off), so that execution is read
    back (tests/book/test_notebooks.py); otherwise the chapter is executed here on
    ``broad_cache``."""
    from tests.book.test_notebooks import built_execution, execute, glued

    chapter = ROOT / "book" / "method3-complementary.md"
    (trials,) = [n.trials for n in datasets.BOOK_NEEDS if n.sections[0].startswith("Method 3")]
    # _no_reference: the default cache only
    reused = built_execution(chapter) if find("broad", trials=trials) is not None else None
    if reused is not None:
        nb, values = reused
    else:
        env = {
            "IMUTUTORIAL_DATA": str(broad_cache),
            "IMUTUTORIAL_REFERENCE_DATA": "",
            "PYTHONPATH": str(ROOT),
        }
        nb = execute(chapter, env)
        values = glued(nb)
    outputs = "".join(str(o.get("text", "")) for cell in nb.cells for o in cell.get("outputs", []))
    assert "BROAD (trials" not in outputs, "the BROAD section was skipped"
    assert float(values["broad_m3"]) > 0 and float(values["broad_vqf"]) > 0
    assert values["broad_worst"].startswith(("02_", "07_", "16_", "31_"))
