"""Every exception class the product defines derives from a documented root of its layer
(docs/dev/architecture.md "Errors"), so a caller that catches the root catches all of them."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path

from starlette.exceptions import HTTPException

from app.errors import KneetuneError
from plant.types import PlantError
from server.problems import ApiError

ROOT = Path(__file__).resolve().parents[1]

ROOTS: dict[str, tuple[type[BaseException], ...]] = {
    "plant": (PlantError,),
    "tuner": (ValueError, KeyError),
    "sim": (PlantError, ValueError, KeyError),
    "app": (KneetuneError, PlantError),
    "server": (KneetuneError, ApiError, HTTPException),
}
"""The roots each layer's exception classes derive from: bad input to the pure layers is a
ValueError (KeyError for an unknown name); a plant's failure a PlantError; an application
error a KneetuneError; an HTTP error of the server's own an ApiError, or the framework's
HTTPException where FastAPI must see one (a body read past its limit)."""


def product_modules(package: str) -> list[str]:
    names = [package]
    for info in pkgutil.walk_packages([str(ROOT / package)], prefix=f"{package}."):
        if not info.name.endswith(".__main__"):  # the CLI alias runs on import
            names.append(info.name)
    return names


def defined_exceptions(package: str) -> list[type[BaseException]]:
    out = []
    for name in product_modules(package):
        module = importlib.import_module(name)
        for _, obj in inspect.getmembers(module, inspect.isclass):
            if issubclass(obj, BaseException) and obj.__module__ == name:
                out.append(obj)
    return out


def test_every_exception_class_derives_from_its_layers_root() -> None:
    stray = []
    seen = 0
    for package, roots in ROOTS.items():
        for cls in defined_exceptions(package):
            seen += 1
            if not issubclass(cls, roots):
                names = ", ".join(r.__name__ for r in roots)
                stray.append(f"{cls.__module__}.{cls.__qualname__} (derive it from {names})")
    assert stray == [], "exception classes outside their layer's roots: " + "; ".join(stray)
    assert seen >= 20, f"only {seen} exception classes found: is the module walk broken?"


def test_the_errors_the_hierarchy_once_missed_are_in_it() -> None:
    from app.device.errors import ErrorCode, ProtocolError
    from app.errors import ForbiddenError, ImplausibleRunError

    assert issubclass(ProtocolError, PlantError)
    assert issubclass(ImplausibleRunError, KneetuneError)
    assert issubclass(ForbiddenError, KneetuneError)
    err = ProtocolError(ErrorCode.BAD_FIELD, "n=0: need an integer >= 1", "n")
    assert (err.code, err.field, str(err)) == (
        "BAD_FIELD",
        "n",
        "BAD_FIELD: n=0: need an integer >= 1",
    )
