"""Cycles' light groups: which light belongs to which group, and the scene each group's
layer is baked from.

Membership is Cycles' (``intern/cycles/blender/object.cpp``, ``light.cpp``, ``world.cpp``
and ``scene/object.cpp``): an object's ``lightgroup``, else its instancer's; the world's
``lightgroup`` for the sky, the environment and the suns found in it; a name the view
layer does not list is no group. Radiosity is linear in emission, so the bakes of the
groups' light alone add up to the bake with all light.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..core.scene import SceneInput, Texture
from .lights import convert_light

NO_GROUP = ""  # light in no (listed) light group
LAYER_SUFFIX = "_LG_"  # <Attribute>_LG_<group>; <Attribute>_LG_ is light in no group


def view_layer_groups(view_layer) -> list[str]:
    """The view layer's light group names, in its order."""
    return [g.name for g in getattr(view_layer, "lightgroups", ())]


def layer_name(attribute: str, group: str) -> str:
    """The attribute holding ``group``'s layer of the bake ``attribute``."""
    from .attributes import fit_name

    return fit_name(attribute, LAYER_SUFFIX + group)


def _group(obj, parent, names: set) -> str:
    """Cycles: the object's own group, else its instancer's; unlisted names are none."""
    name = getattr(obj, "lightgroup", "") or (getattr(parent, "lightgroup", "") if parent
                                               else "")
    return name if name in names else NO_GROUP


def light_object_groups(depsgraph, names: set) -> list[str]:
    """The group of each lamp ``extract.extract_scene`` converts, in its order: the same
    walk over the depsgraph (extract.py does not say which object a light came from)."""
    out = []
    for inst in depsgraph.object_instances:
        ob = inst.object
        if ob.type != "LIGHT":
            continue
        src = ob.original
        par = inst.parent.original if inst.is_instance and inst.parent else None
        if src.hide_render or (par is not None and par.hide_render):
            continue
        if convert_light(ob, ob.data, inst.matrix_world, []) is None:
            continue
        out.append(_group(src, par, names))
    return out


@dataclasses.dataclass(frozen=True)
class Membership:
    """Which group each source of an extraction's scene belongs to."""

    groups: tuple  # the view layer's groups, then NO_GROUP
    tri_group: np.ndarray  # (T,) index into groups of each triangle's object
    light_group: np.ndarray  # (len(scene.lights),) index into groups of each light
    world_group: int  # index into groups of the sky and environment


def membership(extraction, depsgraph, view_layer, world, *, include_lights: bool,
               include_world: bool) -> Membership:
    """Each triangle's, light's and the world's group (call right after the extraction,
    on the same depsgraph)."""
    listed = view_layer_groups(view_layer)
    names = set(listed)
    groups = (*listed, NO_GROUP)
    index = {g: i for i, g in enumerate(groups)}
    scene = extraction.scene
    per_target = np.array([index[_group(t.object(), t.instancer(), names)]
                           for t in extraction.targets], np.int64)
    tri_group = per_target[extraction.tri_target] if len(per_target) else np.zeros(0, np.int64)
    world_group = index[_group(world, None, names)] if world is not None else index[NO_GROUP]
    lamps = light_object_groups(depsgraph, names) if include_lights else []
    n = len(scene.lights)
    if len(lamps) > n or (not include_world and len(lamps) != n):
        raise RuntimeError(f"light groups: {len(lamps)} lamps found, the extraction has {n}")
    # the rest are the suns extract.py appended from the world
    light_group = np.array([index[g] for g in lamps] + [world_group] * (n - len(lamps)),
                           np.int64)
    return Membership(groups, tri_group, light_group, world_group)


def emits(scene: SceneInput) -> bool:
    """Does ``scene`` emit any light (as core.prepare decides: per-corner emission, where
    given, replaces the materials')? A group that does not has a black layer."""
    if scene.lights or np.max(scene.sky) > 0:
        return True
    env = scene.environment
    if env is not None and env.radiance.max() > 0:
        return True
    if scene.corner_emission is None:
        return bool(np.asarray(scene.emission)[scene.tri_material].max(initial=0.0) > 0)
    tex = scene.texture
    return bool(scene.corner_emission.max(initial=0.0) > 0 or (
        tex is not None and tex.emission.max(initial=0.0) > 0))


def group_scene(scene: SceneInput, m: Membership, g: int) -> SceneInput:
    """``scene`` lit by group ``g`` alone: the other groups' lamps removed, their
    emission zeroed, the sky and environment only if the world is in ``g``.

    Emissive materials are split per group in every group's scene alike, so that all
    of them are cut into the same patches (a patch holds one material)."""
    tri_material = np.asarray(scene.tri_material, np.int64)
    emission = np.asarray(scene.emission, np.float64)
    reflectance = np.asarray(scene.reflectance, np.float64)
    emissive = np.any(emission > 0, axis=1)[tri_material]
    if np.any(emissive):
        ng = len(m.groups)
        pair = tri_material[emissive] * ng + m.tri_group[emissive]
        pairs, inverse = np.unique(pair, return_inverse=True)
        mats, grps = pairs // ng, pairs % ng
        tri_material = tri_material.copy()
        tri_material[emissive] = len(emission) + inverse
        reflectance = np.concatenate([reflectance, reflectance[mats]])
        emission = np.concatenate([emission, emission[mats] * (grps == g)[:, None]])
    out = ~(m.tri_group == g)
    corner_emission = scene.corner_emission
    if corner_emission is not None:
        corner_emission = np.where(out[:, None, None], 0.0, corner_emission)
    texture = scene.texture
    if texture is not None:
        rows = np.repeat(out, np.asarray(texture.cuts, np.int64) ** 2)
        texture = Texture(texture.cuts, texture.reflectance,
                          np.where(rows[:, None], 0.0, texture.emission))
    world = m.world_group == g
    return dataclasses.replace(
        scene, tri_material=tri_material, reflectance=reflectance, emission=emission,
        lights=[light for light, lg in zip(scene.lights, m.light_group, strict=True)
                if lg == g],
        sky=np.asarray(scene.sky) if world else np.zeros(3),
        environment=scene.environment if world else None,
        corner_emission=corner_emission, texture=texture,
    )
