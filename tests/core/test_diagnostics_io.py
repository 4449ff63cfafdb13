import json
import os

import pytest

from popddl.diagnostics import Diagnostic, PopddlError, error, has_errors
from popddl.util.io import atomic_write_json, atomic_write_text


def test_diagnostic_format_has_location_breadcrumb_expected_found():
    d = Diagnostic(
        "error", "P001", "unexpected token", file="d.pddl", line=3, column=7,
        breadcrumb=("domain 'x'", "action 'open'"), expected="a parameter list", found="')'",
    )
    text = d.format()
    assert text.startswith("d.pddl:3:7: error[P001]: unexpected token")
    assert "in domain 'x' > action 'open'" in text
    assert "expected a parameter list" in text and "found ')'" in text
    data = d.to_json()
    assert data["line"] == 3 and data["breadcrumb"] == ["domain 'x'", "action 'open'"]


def test_error_helper_and_has_errors():
    exc = error("D002", "episode has no steps", file="ep/annotations.json")
    assert isinstance(exc, PopddlError)
    assert "ep/annotations.json: error[D002]" in str(exc)
    assert has_errors(exc.diagnostics)
    assert not has_errors([Diagnostic("warning", "C100", "x")])


def test_atomic_write_leaves_no_partial_file(tmp_path):
    target = tmp_path / "out" / "r.json"
    atomic_write_json(target, {"a": 1})
    assert json.loads(target.read_text()) == {"a": 1}

    class Boom:
        def __str__(self):
            raise RuntimeError("interrupted")

    with pytest.raises(TypeError):
        atomic_write_json(target, {"a": Boom()})
    # The old content survives and no temporary file is left behind.
    assert json.loads(target.read_text()) == {"a": 1}
    assert os.listdir(target.parent) == ["r.json"]
    atomic_write_text(target, "x")
    assert target.read_text() == "x"


def test_atomic_write_gives_ordinary_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "r.txt", "x")
    finally:
        os.umask(old)
    assert (path.stat().st_mode & 0o777) == 0o644


def test_read_json_locates_every_failure(tmp_path):
    from popddl.util.io import read_json

    good = tmp_path / "s.json"
    good.write_text('{"a": [1, 2]}')
    assert read_json(good, "R010", "scene") == {"a": [1, 2]}
    bad = tmp_path / "bad.json"
    bad.write_text('{\n  "a": [1,\n}')
    with pytest.raises(PopddlError) as exc:
        read_json(bad, "R010", "scene")
    d = exc.value.diagnostics[0]
    assert (d.code, d.line, d.file) == ("R010", 3, str(bad)) and "not valid JSON" in d.message
    latin = tmp_path / "latin.json"
    latin.write_bytes(b'{"name": "H\xe5kan"}')
    for path, words in ((tmp_path / "none.json", "not found"), (tmp_path, "a directory"),
                        (latin, "not UTF-8")):
        with pytest.raises(PopddlError) as exc:
            read_json(path, "R011", "prior")
        assert words in exc.value.diagnostics[0].message
