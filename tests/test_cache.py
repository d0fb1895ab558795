"""The cache of remembered facts: round trip, damaged files, and a folder it cannot use."""

from __future__ import annotations

from kinesics import cache


def test_a_fact_is_recalled_by_its_key_and_replaced(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache.cache_root() == tmp_path / "kinesics"
    assert cache.recall("facts.json", "a") is None
    cache.remember("facts.json", "a", True)
    cache.remember("facts.json", "b", [1, 2])
    cache.remember("facts.json", "a", False)
    assert cache.recall("facts.json", "a") is False
    assert cache.recall("facts.json", "b") == [1, 2]
    assert [p.name for p in (tmp_path / "kinesics").iterdir()] == ["facts.json"]  # no temp


def test_a_damaged_or_foreign_file_is_no_fact(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    root = tmp_path / "kinesics"
    root.mkdir()
    for text in ("{not json", "[1, 2]", ""):
        (root / "facts.json").write_text(text)
        assert cache.recall("facts.json", "a") is None
    cache.remember("facts.json", "a", 1)  # a damaged file is replaced
    assert cache.recall("facts.json", "a") == 1


def test_the_oldest_facts_go_first(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(cache, "_MAX_FACTS", 3)
    for k in "abcd":
        cache.remember("facts.json", k, k)
    assert [cache.recall("facts.json", k) for k in "abcd"] == [None, "b", "c", "d"]


def test_a_folder_it_cannot_use_is_no_error(monkeypatch, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    cache.remember("facts.json", "a", 1)
    assert cache.recall("facts.json", "a") is None
