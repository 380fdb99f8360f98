"""Every public function and class documents all of its parameters (numpydoc), and cites the paper in the core."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest
from numpydoc.docscrape import ClassDoc, FunctionDoc

import mwip
import mwip_cosim
import verification


def public_objects():
    for package in (mwip, mwip_cosim, verification):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            module = importlib.import_module(info.name)
            for name, obj in vars(module).items():
                if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                    continue
                if inspect.isfunction(obj) or inspect.isclass(obj):
                    yield f"{module.__name__}.{name}", obj


OBJECTS = dict(public_objects())


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_parameters_are_documented(name):
    obj = OBJECTS[name]
    assert inspect.getdoc(obj), f"{name} has no docstring"
    if inspect.isclass(obj):
        if issubclass(obj, Exception):
            return
        doc = ClassDoc(obj, config={"show_class_members": False})
        # dataclasses and named tuples document their fields as Attributes
        documented = {p.name for p in doc["Parameters"]} | {p.name for p in doc["Attributes"]}
        target = obj
    else:
        documented = {p.name for p in FunctionDoc(obj)["Parameters"]}
        target = obj
    names = set()
    for p in inspect.signature(target).parameters.values():
        if p.name in ("self", "cls"):
            continue
        names.add(("**" if p.kind is p.VAR_KEYWORD else "*" if p.kind is p.VAR_POSITIONAL else "") + p.name)
    # numpydoc lists "a, b : float" as one entry
    documented = {part.strip() for entry in documented for part in entry.split(",")}
    missing = sorted(n for n in names if n not in documented and n.lstrip("*") not in documented)
    assert not missing, f"{name}: undocumented parameter(s) {missing}"


CORE_FUNCTIONS = sorted(n for n in OBJECTS if n.startswith("mwip.core.") and inspect.isfunction(OBJECTS[n]))


@pytest.mark.parametrize("name", CORE_FUNCTIONS)
def test_core_functions_cite_an_equation(name):
    doc = inspect.getdoc(OBJECTS[name]).lower()
    assert "eq." in doc or "eqs." in doc


FUNCTIONS = sorted(n for n, obj in OBJECTS.items() if inspect.isfunction(obj))


@pytest.mark.parametrize("name", FUNCTIONS)
def test_public_functions_have_type_hints(name):
    sig = inspect.signature(OBJECTS[name])
    missing = [p.name for p in sig.parameters.values() if p.annotation is inspect.Parameter.empty]
    assert not missing, f"{name}: parameters without a type hint: {missing}"
    assert sig.return_annotation is not inspect.Signature.empty, f"{name}: no return type hint"
