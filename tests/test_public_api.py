"""The public API: ``from bayesmotion import ...`` is all a plugin author needs."""

from __future__ import annotations

import subprocess
import sys

import pytest

import bayesmotion


@pytest.mark.parametrize("name", list(bayesmotion._PUBLIC))
def test_every_public_name_resolves_to_the_object_its_module_defines(name):
    import importlib

    value = getattr(bayesmotion, name)
    module = importlib.import_module(bayesmotion._PUBLIC[name])
    assert value is getattr(module, name)
    assert name in dir(bayesmotion)


def test_public_modules_resolve_to_the_modules():
    from bayesmotion.data import input_files

    assert bayesmotion.input_files is input_files
    assert set(bayesmotion.__all__) == {"__version__", *bayesmotion._PUBLIC,
                                        *bayesmotion._PUBLIC_MODULES}


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'Priro'"):
        bayesmotion.Priro  # noqa: B018


def test_the_public_names_cover_what_a_plugin_of_each_kind_derives_from():
    from bayesmotion.interfaces import KINDS

    for cls in [*KINDS.values(), bayesmotion.PluginConfig]:
        assert getattr(bayesmotion, cls.__name__) is cls


def test_importing_bayesmotion_loads_none_of_the_framework_until_asked():
    """``import bayesmotion`` is cheap (a script that only wants the version does not load
    numpy, OmegaConf or the plugins), and a name loads only its own module."""
    code = ("import sys, bayesmotion; "
            "print(sorted(m for m in sys.modules if m.startswith('bayesmotion.'))); "
            "print('numpy' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.split("\n")[:2] == ["[]", "False"]
