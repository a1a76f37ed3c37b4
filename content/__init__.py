"""Training content: routines and programs as data files.

Pure data and its loader; imports nothing else of the project. Routines refer to clips by
stable names that the clip library resolves (``routine_problems`` takes the resolver), and
``content.catalog`` lists the bundled clips a fresh library is seeded from.
"""

from content.catalog import (
    BUNDLED_CATALOG,
    Catalog,
    CatalogClip,
    catalog_to_toml,
    load_catalog,
    parse_catalog,
)
from content.check import ClipResolver, Problem, program_problems, routine_problems
from content.errors import ContentError
from content.formats import (
    load_program,
    load_routine,
    parse_program,
    parse_routine,
    program_to_toml,
    routine_to_toml,
)
from content.loader import BUNDLED_CONTENT, ContentSet, load_folders
from content.model import (
    LEVELS,
    STYLES,
    TEMPO_MAX,
    TEMPO_MIN,
    Program,
    ProgramDay,
    Routine,
    Segment,
)

__all__ = [
    "BUNDLED_CATALOG",
    "BUNDLED_CONTENT",
    "LEVELS",
    "STYLES",
    "TEMPO_MAX",
    "TEMPO_MIN",
    "Catalog",
    "CatalogClip",
    "ClipResolver",
    "ContentError",
    "ContentSet",
    "Problem",
    "Program",
    "ProgramDay",
    "Routine",
    "Segment",
    "catalog_to_toml",
    "load_catalog",
    "load_folders",
    "load_program",
    "load_routine",
    "parse_catalog",
    "parse_program",
    "parse_routine",
    "program_problems",
    "program_to_toml",
    "routine_problems",
    "routine_to_toml",
]
