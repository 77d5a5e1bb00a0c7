"""Every error class carfuse defines derives from the one base, CarfuseError."""

import importlib
import inspect
import pkgutil

import carfuse
from carfuse.errors import CarfuseError


def _library_error_classes():
    for info in pkgutil.walk_packages(carfuse.__path__, prefix="carfuse."):
        module = importlib.import_module(info.name)
        for _, obj in inspect.getmembers(module, inspect.isclass):
            if obj.__module__ == module.__name__ and issubclass(obj, Exception):
                if issubclass(obj, Warning):  # warnings are not refusals
                    continue
                yield obj


def test_every_library_exception_derives_from_carfuse_error():
    classes = list(_library_error_classes())
    assert len(classes) >= 20, "the walk found too few error classes to be the whole library"
    strays = [
        f"{c.__module__}.{c.__qualname__}" for c in classes if not issubclass(c, CarfuseError)
    ]
    assert strays == []
