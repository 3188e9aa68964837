"""Every name a package exports lazily (motorlab._util.lazy_exports) resolves: a module moved
or a name dropped from its module must not leave a public name that fails on first use."""

from __future__ import annotations

import importlib

import pytest

PACKAGES = [
    "motorlab.analysis",
    "motorlab.export",
    "motorlab.planning.power",
    "motorlab.report",
]


@pytest.mark.parametrize("package", PACKAGES)
def test_every_lazily_exported_name_resolves(package):
    module = importlib.import_module(package)
    missing = []
    for name in module.__all__:
        try:
            getattr(module, name)
        except AttributeError as exc:
            missing.append(f"{name}: {exc}")
    assert missing == []
