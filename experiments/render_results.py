"""Render every ``docs/results/<topic>.md`` from its ``docs/results/<topic>.json``.

Usage::

    python experiments/render_results.py            # rewrite the .md files
    python experiments/render_results.py --check    # exit 1 naming each .md that differs from its JSON
    python experiments/render_results.py --dir DIR  # another results folder (tests)

JSON schema of one topic (every cell is a string, so numbers keep the digits they were measured with)::

    {"title": str, "intro": str (optional), "images": [{"path": str, "caption": str}] (optional),
     "tables": [{"title": str, "command": str, "date": "YYYY-MM-DD", "machine": str,
                 "columns": [str] (optional), "rows": [[str, ...]] (optional), "notes": [str] (optional),
                 "images": [{"path": str, "caption": str}] (optional)}]}

A page of cases grouped by principle (``reliability.json``) has, instead of (or besides) ``tables``::

    {"command": str, "date": str, "machine": str,
     "principles": [{"id": str, "title": str, "rule": str}],
     "cases": [{"principle": id, "case": str, "test": str, "before": str, "after": str}],
     "notes": [str] (optional)}

and renders one section per principle, in the order listed, each with its rule and a table of its cases;
a case naming an unknown principle is an error.

``command`` may span several lines (one command per line). A table without ``columns`` is a measurement
reported in its ``notes`` only; it still states its command, date and machine. Image paths are relative
to the results folder (``../img/x.png``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parent.parent / "docs" / "results"
SCRIPT = "experiments/render_results.py"
DATE = re.compile(r"^\d{4}-\d{2}-\d{2}$")


def header(json_name: str) -> str:
    """The first line of every generated page."""
    return f"<!-- Generated from {json_name} by {SCRIPT}; do not edit by hand: edit the JSON and rerun it. -->"


def _require(obj: dict[str, Any], key: str, kind: type, where: str) -> Any:
    if key not in obj:
        raise ValueError(f"{where}: missing key {key!r}")
    value = obj[key]
    if not isinstance(value, kind):
        raise ValueError(f"{where}: {key!r} must be {kind.__name__}, not {type(value).__name__}")
    return value


def _strings(value: Any, where: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{where}: must be a list of strings")
    return list(value)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _images(images: Any, where: str) -> list[str]:
    if not isinstance(images, list):
        raise ValueError(f"{where}: 'images' must be a list")
    lines = []
    for i, image in enumerate(images):
        at = f"{where} image {i}"
        if not isinstance(image, dict):
            raise ValueError(f"{at}: must be an object")
        lines.append(f"![{_require(image, 'caption', str, at)}]({_require(image, 'path', str, at)})")
    return lines


def _table(table: dict[str, Any], where: str) -> list[str]:
    out = [f"## {_require(table, 'title', str, where)}", ""]
    command = _require(table, "command", str, where)
    date = _require(table, "date", str, where)
    if not DATE.match(date):
        raise ValueError(f"{where}: date {date!r} is not YYYY-MM-DD")
    machine = _require(table, "machine", str, where)
    if "\n" in command:
        out += ["Command:", "", "```bash", command, "```", ""]
    else:
        out += [f"Command: `{command}`", ""]
    out += [f"Date: {date}", "", f"Machine: {machine}", ""]
    if "columns" in table:
        columns = _strings(table["columns"], f"{where} columns")
        rows = table.get("rows", [])
        if not isinstance(rows, list):
            raise ValueError(f"{where}: 'rows' must be a list")
        out.append("| " + " | ".join(_cell(c) for c in columns) + " |")
        out.append("|" + "---|" * len(columns))
        for r, row in enumerate(rows):
            cells = _strings(row, f"{where} row {r}")
            if len(cells) != len(columns):
                raise ValueError(f"{where} row {r}: {len(cells)} cells for {len(columns)} columns")
            out.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        out.append("")
    for note in _strings(table.get("notes", []), f"{where} notes"):
        out += [note, ""]
    images = _images(table.get("images", []), where)
    for line in images:
        out += [line, ""]
    return out


CASE_KEYS = ("principle", "case", "test", "before", "after")


def _cases(data: dict[str, Any], where: str) -> list[str]:
    """The sections of a page of cases grouped by principle (see the module docstring)."""
    out = _stated(data, where)
    principles = _require(data, "principles", list, where)
    cases = _require(data, "cases", list, where)
    order: dict[str, list[list[str]]] = {}
    titles: dict[str, tuple[str, str]] = {}
    for i, item in enumerate(principles):
        at = f"{where} principle {i}"
        if not isinstance(item, dict):
            raise ValueError(f"{at}: must be an object")
        pid = _require(item, "id", str, at)
        if pid in order:
            raise ValueError(f"{at}: principle {pid!r} listed twice")
        order[pid] = []
        titles[pid] = (_require(item, "title", str, at), _require(item, "rule", str, at))
    for i, case in enumerate(cases):
        at = f"{where} case {i}"
        if not isinstance(case, dict):
            raise ValueError(f"{at}: must be an object")
        cells = [_require(case, key, str, at) for key in CASE_KEYS]
        extra = sorted(set(case) - set(CASE_KEYS))
        if extra:
            raise ValueError(f"{at}: unknown keys {extra}")
        if cells[0] not in order:
            raise ValueError(f"{at}: principle {cells[0]!r} is not one of {list(order)}")
        order[cells[0]].append(cells[1:])
    out += [f"Cases: {len(cases)}, by principle: " + ", ".join(f"{pid} {len(rows)}" for pid, rows in order.items()), ""]
    for pid, rows in order.items():
        title, rule = titles[pid]
        out += [f"## {title} (`{pid}`)", "", rule, ""]
        if not rows:
            out += ["No case yet.", ""]
            continue
        out += ["| case | before | after | test |", "|---|---|---|---|"]
        out += ["| " + " | ".join(_cell(c) for c in (case, before, after, test)) + " |"
                for case, test, before, after in rows]
        out.append("")
    for note in _strings(data.get("notes", []), f"{where} notes"):
        out += [note, ""]
    return out


def _stated(data: dict[str, Any], where: str) -> list[str]:
    """The command, date and machine lines of a page of cases."""
    command = _require(data, "command", str, where)
    date = _require(data, "date", str, where)
    if not DATE.match(date):
        raise ValueError(f"{where}: date {date!r} is not YYYY-MM-DD")
    machine = _require(data, "machine", str, where)
    lines = ["Command:", "", "```bash", command, "```", ""] if "\n" in command else [f"Command: `{command}`", ""]
    return [*lines, f"Date: {date}", "", f"Machine: {machine}", ""]


def render(data: dict[str, Any], json_name: str) -> str:
    """The Markdown page of one topic's JSON object."""
    where = json_name
    if not isinstance(data, dict):
        raise ValueError(f"{where}: the top level must be an object")
    lines = [header(json_name), "", f"# {_require(data, 'title', str, where)}", ""]
    intro = data.get("intro", "")
    if not isinstance(intro, str):
        raise ValueError(f"{where}: 'intro' must be a string")
    if intro:
        lines += [intro, ""]
    for line in _images(data.get("images", []), where):
        lines += [line, ""]
    if "cases" in data:
        lines += _cases(data, where)
    tables = data.get("tables", []) if "cases" in data else _require(data, "tables", list, where)
    if not isinstance(tables, list):
        raise ValueError(f"{where}: 'tables' must be a list")
    for i, table in enumerate(tables):
        if not isinstance(table, dict):
            raise ValueError(f"{where} table {i}: must be an object")
        lines += _table(table, f"{where} table {i} ({table.get('title', '?')})")
    while lines and lines[-1] == "":
        lines.pop()
    return "\n".join(lines) + "\n"


def expected(results: Path) -> dict[Path, str]:
    """Each ``<topic>.md`` path and the text its ``<topic>.json`` generates."""
    pages: dict[Path, str] = {}
    for source in sorted(results.glob("*.json")):
        data = json.loads(source.read_text(encoding="utf-8"))
        pages[source.with_suffix(".md")] = render(data, source.name)
    return pages


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def put_table(path: Path, entry: dict[str, Any], page_title: str) -> Path:
    """Put one table into a topic's JSON (atomically): it replaces the table of the same title, or is appended; a
    new page gets ``page_title``. The experiments' ``--json`` writers all go through here."""
    page: dict[str, Any] = (json.loads(path.read_text(encoding="utf-8")) if path.exists()
                            else {"title": page_title, "tables": []})
    page["tables"] = [*(t for t in page.get("tables", []) if t.get("title") != entry["title"]), entry]
    _write_atomic(path, json.dumps(page, indent=2, ensure_ascii=False) + "\n")
    return path


def add_table_arguments(parser: argparse.ArgumentParser, command: str, date: str | None = None) -> None:
    """The options every table writer takes: the table's ``--command``, ``--date`` (default ``date``, else
    today), ``--machine`` and ``--note`` (repeatable)."""
    import datetime

    parser.add_argument("--command", default=command, help="the table's command (default: %(default)s)")
    parser.add_argument("--date", default=date or datetime.date.today().isoformat(),
                        help="the table's date (default: %(default)s)")
    parser.add_argument("--machine", default="2-core Intel Xeon CPU, no GPU, shared with other jobs")
    parser.add_argument("--note", action="append")


def copy_image(src: Path, dest: Path, caption: str) -> list[dict[str, str]]:
    """Copy a plot into the image folder beside the results (``docs/img``); the ``images`` list of a table that
    shows it (empty when ``src`` is missing)."""
    if not src.is_file():
        return []
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dest)
    return [{"path": f"../img/{dest.name}", "caption": caption}]


def write(results: Path) -> list[Path]:
    """Rewrite the pages that differ from their JSON; returns the ones written."""
    written = []
    for path, text in expected(results).items():
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            _write_atomic(path, text)
            written.append(path)
    return written


def check(results: Path) -> list[Path]:
    """The pages that differ from (or lack) what their JSON generates, and generated pages without a JSON."""
    pages = expected(results)
    stale = [p for p, text in pages.items() if not p.exists() or p.read_text(encoding="utf-8") != text]
    for md in sorted(results.glob("*.md")):
        if md not in pages and md.read_text(encoding="utf-8").startswith("<!-- Generated from "):
            stale.append(md)
    return stale


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--check", action="store_true", help="exit 1 naming each .md that differs from its JSON")
    parser.add_argument("--dir", type=Path, default=RESULTS_DIR, help="results folder (default: docs/results)")
    args = parser.parse_args(argv)
    try:
        if args.check:
            stale = check(args.dir)
            for path in stale:
                print(f"{path}: differs from what {path.with_suffix('.json').name} generates", file=sys.stderr)
            if stale:
                print(f"run: python {SCRIPT}", file=sys.stderr)
                return 1
            return 0
        for path in write(args.dir):
            print(f"wrote {path}")
        return 0
    except (ValueError, json.JSONDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
