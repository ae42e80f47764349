"""The pipeline's parameter sections: each a config dataclass whose fields are the section's
parameters and whose defaults are theirs. ``core.schema`` describes them and ``core.params``
reads files against them; both import this module, neither the other's tables."""
from __future__ import annotations

import dataclasses
from typing import Any, Iterable

from .controllers import ControllerConfig
from .estimation import EstimatorConfig
from .features import MatcherConfig
from .mount import MountConfig
from .switching import PolicyConfig

#: section name -> its config dataclass, in the order the params file and the table list them
SECTIONS = {'controller': ControllerConfig, 'policy': PolicyConfig,
            'estimator': EstimatorConfig, 'mount': MountConfig, 'matcher': MatcherConfig}


def field_defaults(section: str) -> dict[str, Any]:
    """Dotted name -> default for each field of a section's dataclass."""
    cls = SECTIONS[section]
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            val = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            val = f.default_factory()  # type: ignore[misc]
        else:
            continue
        if isinstance(val, tuple):
            val = list(val)
        out[f'{section}.{f.name}'] = val
    return out


def all_defaults(sections: Iterable[str] = tuple(SECTIONS)) -> dict[str, Any]:
    """Dotted name -> default for every field of ``sections`` (default: all)."""
    out = {}
    for s in sections:
        out.update(field_defaults(s))
    return out
