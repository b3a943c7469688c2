"""read_json_object: one clear InputError line naming the file for every bad metadata file."""

from __future__ import annotations

import pytest

from saa.core.errors import InputError
from saa.io.table import read_json_object


@pytest.mark.parametrize("data,match", [
    (b'{"fps": 30', "not valid JSON"), (b"[1, 2]", "must hold a JSON object"),
    (b"\xff\xfe{}", "not valid JSON"),
])
def test_bad_json_names_the_file(tmp_path, data, match):
    p = tmp_path / "meta.json"
    p.write_bytes(data)
    with pytest.raises(InputError, match=f"^{p}: {match}"):
        read_json_object(p)


def test_a_json_object_is_returned(tmp_path):
    p = tmp_path / "run.json"
    p.write_text('{"frames": 3, "config": {"tbd": {}}}', encoding="utf-8")
    assert read_json_object(p) == {"frames": 3, "config": {"tbd": {}}}
