"""docs/formats.md names exactly the columns and keys the format owners write, so it cannot drift from them."""

from __future__ import annotations

import re
from pathlib import Path

from mucaslam.core import choices, stamps
from mucaslam.labels import table as labels
from mucaslam.nets import sidecar
from mucaslam.slam import vocab

DOC = Path(__file__).resolve().parents[2] / "docs" / "formats.md"


def _rows() -> dict[str, str]:
    rows = {}
    for line in DOC.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and len(cells) == 2 and not set(cells[0]) <= {"-", " "}:
            rows[cells[0]] = cells[1]
    return rows


def _quoted(text: str) -> list[str]:
    return re.findall(r"`([^`]+)`", text)


def _metadata_keys(text: str) -> set[str]:
    return {q for q in _quoted(text) if q.startswith("mucaslam.")}


def test_labels_row_matches_the_labels_owner() -> None:
    row = _rows()["labels"]
    columns = re.search(r"`([^`]*: string[^`]*)`", row)
    assert columns is not None
    assert [c.split(":")[0].strip() for c in columns.group(1).split(",")] == list(labels.COLUMNS)
    types = {c.split(":")[0].strip(): c.split(":")[1].strip() for c in columns.group(1).split(",")}
    assert types == {f.name: str(f.type) for f in labels.SCHEMA}
    keys = {labels.CONFIG_KEY, labels.FORMAT_KEY, labels.CHUNKS_KEY}
    assert _metadata_keys(row) == {k.decode() for k in keys}


def test_selection_row_matches_the_choices_owner() -> None:
    row = _rows()["selection"]
    columns = next(q for q in _quoted(row) if q.startswith("sequence,"))
    assert [c.strip() for c in columns.split(",")] == list(choices.COLUMNS)
    assert _metadata_keys(row) == {choices.CONFIG_KEY.decode()}
    assert set(choices.METADATA_KEYS) <= set(_quoted(row))


def test_models_row_matches_the_sidecar_owner() -> None:
    row = _rows()["models"]
    sidecar_part = row[row.index("sidecar"):row.index("An image network")]
    named = {q for q in _quoted(sidecar_part) if re.fullmatch(r"[a-z_]+", q)}
    assert named == {*sidecar.KEYS, *sidecar.SECTIONS, "export"}
    assert f"`{sidecar.SIDECAR_FORMAT}`" in sidecar_part
    built = sidecar.build_sidecar(preset="p", head="classify", threshold=1.0, input_json={},
                                  section=("architecture", {}))
    assert set(built) == {*sidecar.KEYS, "architecture"}


def test_stamps_row_matches_the_stamps_owner(tmp_path: Path) -> None:
    row = _rows()["up-to-date stamps"]
    assert f"`{stamps.STAMP_FORMAT}`" in row
    out = tmp_path / "out.txt"
    out.write_text("x")
    path = stamps.Stamp("s", {}, {}).write(out)
    assert f"`<file>{path.name[len(out.name):]}`" in row
    written = stamps.Stamp.read(out)
    assert written is not None and set(written) == set(stamps.KEYS)
    assert [q for q in _quoted(row) if q in stamps.KEYS] == list(stamps.KEYS)


def test_vocabulary_row_matches_the_vocabulary_owner() -> None:
    row = _rows()["vocabulary"]
    assert f"`{vocab.meta_path(Path('voc.txt')).name}`" in row
    assert [q for q in _quoted(row) if q in vocab.META_KEYS] == list(vocab.META_KEYS)


def test_owner_table_names_modules_and_error_classes_that_exist() -> None:
    import importlib

    from mucaslam.core import errors

    text = DOC.read_text(encoding="utf-8")
    owners = text[text.index("## One owner per format"):]
    rows = [line for line in owners.splitlines() if line.startswith("| ") and "`mucaslam." in line]
    assert len(rows) == 7
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        modules = [importlib.import_module(m) for m in re.findall(r"`(mucaslam\.[\w.]+)`", cells[1])]
        error = cells[2].strip("`")
        assert modules and (hasattr(errors, error) or hasattr(modules[0], error)), row
