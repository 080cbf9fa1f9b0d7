"""``--plugin``: a module name or a file, imported once, never shadowing a module of the same name."""

import json
import sys

import pytest

from planner.registry import import_plugin, is_plugin_file, plugin_spec


def test_a_file_named_like_a_standard_module_does_not_replace_it(tmp_path):
    (tmp_path / "json.py").write_text("VALUE = 42\n")
    module = import_plugin(str(tmp_path / "json.py"))
    assert module.VALUE == 42 and module is not json and sys.modules["json"] is json
    assert import_plugin(str(tmp_path / "json.py")) is module  # imported once


def test_a_module_name_is_found_in_the_current_directory(tmp_path, monkeypatch):
    (tmp_path / "plugin_here_xyz.py").write_text("VALUE = 7\n")
    monkeypatch.chdir(tmp_path)
    assert import_plugin("plugin_here_xyz").VALUE == 7
    with pytest.raises(ModuleNotFoundError):
        import_plugin("no_such_plugin_xyz")


def test_a_failing_plugin_leaves_no_half_module_behind(tmp_path):
    (tmp_path / "bad_plugin_xyz.py").write_text("raise RuntimeError('broken')\n")
    with pytest.raises(RuntimeError):
        import_plugin(str(tmp_path / "bad_plugin_xyz.py"))
    assert "bad_plugin_xyz" not in sys.modules


def test_files_are_resolved_for_other_processes_and_names_are_kept(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert is_plugin_file("./m.py") and is_plugin_file("lib/m") and not is_plugin_file("pkg.models")
    assert plugin_spec("m.py") == str(tmp_path / "m.py") and plugin_spec("pkg.models") == "pkg.models"
