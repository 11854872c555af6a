"""Coercion of user settings into the env's frozen dataclasses."""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

SettingsT = TypeVar("SettingsT", bound="DataclassInstance")


def coerce_settings(cls: type[SettingsT], value: Any, name: str) -> SettingsT:
    """Accept an instance of ``cls``, a dict of field overrides, or None (the defaults).

    :param cls: the settings dataclass.
    :param value: what the user passed.
    :param name: the keyword the user passed it as (named in errors).
    """
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        unknown = set(value) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"{name} has unknown keys {sorted(unknown)}; valid keys: {sorted(asdict(cls()))}")
        return cls(**value)
    raise ValueError(f"{name} must be a {cls.__name__}, a dict or None, got {type(value).__name__}")
