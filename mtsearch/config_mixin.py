"""One to_dict / from_dict / replace for every config dataclass, with one error path."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar, Self

from mtsearch.readings import without_defaults
from mtsearch.validation import fail, reject_unknown


class ConfigMixin:
    """For frozen dataclasses. READING_DEFAULTS names the readings (SPEC §2.1) that stay out
    of to_dict at their default, so keys made before a reading existed are unchanged;
    STORED_BEFORE does the same for fields whose new default differs from the stored runs'."""

    READING_DEFAULTS: ClassVar[Mapping[str, Any]] = {}
    # Fields added after runs were stored, with the value those runs had: a stored spec without
    # the field means that value, and at that value the field stays out of the run's key
    # (mtsearch.runs.RunSpec), so the stored runs keep their keys.
    STORED_BEFORE: ClassVar[Mapping[str, Any]] = {}

    def to_dict(self) -> dict[str, Any]:
        """The fields as JSON values (tuples as lists)."""
        d = without_defaults(dataclasses.asdict(self), self.READING_DEFAULTS)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = [list(p) if isinstance(p, tuple) else p for p in v]
        return d

    @classmethod
    def from_dict(cls, data: Any) -> Self:
        if not isinstance(data, dict):
            fail(cls.__name__, "from_dict", data, "a mapping of field names to values")
        reject_unknown(cls.__name__, data, [f.name for f in dataclasses.fields(cls)])
        return cls(**data)

    def replace(self, **changes: Any) -> Self:
        return dataclasses.replace(self, **changes)
