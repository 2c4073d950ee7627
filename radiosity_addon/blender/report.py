"""What a bake tells its caller besides the result: structured warnings (no bpy).

A warning is an item (kind, subject, text), so that the operator's report, the command
line (and its ``--json``) and scripts reading the Python API all see the same things and
can pick them by kind instead of by wording. ``str(warning)`` is its text.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

# kinds of warning
COPY = "copy"  # an occurrence cannot hold its result in place: it gets a baked copy
SKIPPED = "skipped"  # an object took no part (no faces, only zero-area faces)
GEOMETRY = "geometry"  # an object takes part differently than it may look (inward normals)
SHARED = "shared"  # a baked mesh is also shown by objects outside the bake
LIBRARY = "library"  # linked from a library: read-only
LIGHT = "light"  # a light is approximated or skipped
WORLD = "world"  # the world is approximated (rendered, averaged) or partly ignored
MATERIAL = "material"  # a material is approximated
LIGHT_GROUPS = "light_groups"  # light group layers were not (all) made
ENGINE = "engine"  # the ray engine (Blender's BVH where Embree is missing: slow)


@dataclass(frozen=True)
class BakeWarning:
    kind: str
    subject: str  # the object, light, world, material or mesh it is about ("" if none)
    text: str  # a sentence for an artist

    def __str__(self) -> str:
        return self.text

    def as_dict(self) -> dict:
        return asdict(self)


def warn(warnings: list | None, kind: str, subject: str, text: str) -> None:
    """Append a warning to ``warnings`` (None: nobody is listening)."""
    if warnings is not None:
        warnings.append(BakeWarning(kind, subject, text))
