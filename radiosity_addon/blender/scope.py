"""Which objects a bake looks at (the UI's "Selected / Visible / Collection" choice)."""

from __future__ import annotations

SCOPES = ("SELECTED", "VISIBLE", "COLLECTION")
# Object types whose evaluated geometry is a mesh (Cycles renders them as triangles).
MESH_TYPES = frozenset({"MESH", "CURVE", "SURFACE", "FONT", "META"})


def is_bake_candidate(obj) -> bool:
    """Mesh-bearing objects, and empties that instance a collection (their instances count)."""
    if obj.type in MESH_TYPES:
        return True
    return (obj.type == "EMPTY" and obj.instance_type == "COLLECTION"
            and obj.instance_collection is not None)


def _render_enabled_objects(layer_collection, out: set[int]) -> None:
    """session_uids of objects reachable through collections that are neither excluded
    from the view layer nor disabled for rendering (an object is rendered if any path is)."""
    if layer_collection.exclude or layer_collection.collection.hide_render:
        return
    for obj in layer_collection.collection.objects:
        out.add(obj.session_uid)
    for child in layer_collection.children:
        _render_enabled_objects(child, out)


def _plain_objects(layer_collection, out: set[int]) -> None:
    """session_uids of objects reachable through collections none of which is a holdout
    in the view layer (an object is a holdout only if every path to it is)."""
    if layer_collection.exclude or layer_collection.holdout:
        return
    for obj in layer_collection.collection.objects:
        out.add(obj.session_uid)
    for child in layer_collection.children:
        _plain_objects(child, out)


def holdouts(view_layer, objects) -> list:
    """The ``objects`` that render as holdouts (the object's Holdout, or a holdout
    collection in the view layer). Cycles bakes such a surface black, while it still
    casts shadows and bounces light: the bake leaves it out of the receivers only."""
    plain: set[int] = set()
    _plain_objects(view_layer.layer_collection, plain)
    return [o for o in objects
            if getattr(o, "is_holdout", False) or o.session_uid not in plain]


def rendered_objects(view_layer) -> list:
    """Candidates a render of ``view_layer`` shows, hidden in the viewport or not: they
    cast shadows and bounce light in the bake as in Cycles, whoever receives it."""
    view_layer.update()
    rendered: set[int] = set()
    _render_enabled_objects(view_layer.layer_collection, rendered)
    return [o for o in view_layer.objects
            if is_bake_candidate(o) and o.session_uid in rendered and not o.hide_render]


def collect_objects(context_or_scene, view_layer=None, scope: str = "VISIBLE",
                    collection=None) -> list:
    """Original objects to bake, in view-layer order.

    * SELECTED: candidates selected in ``view_layer``.
    * VISIBLE: candidates visible in the viewport *and* enabled for rendering (object and
      collection ``hide_render``), i.e. what a render would show.
    * COLLECTION: candidates anywhere inside ``collection`` (nested included) that are in
      the view layer, visible or not: the artist named the set explicitly.
    ``context_or_scene`` is a ``bpy.types.Context`` or a ``Scene``; ``view_layer`` defaults
    to the context's, else the scene's first view layer."""
    scene = getattr(context_or_scene, "scene", None) or context_or_scene
    if view_layer is None:
        view_layer = getattr(context_or_scene, "view_layer", None) or scene.view_layers[0]
    if scope not in SCOPES:
        raise ValueError(f"scope must be one of {SCOPES}, not {scope!r}")
    # Objects linked by a script since the last update are missing from view_layer.objects
    # until the view layer is synced; the extraction evaluates it next anyway.
    view_layer.update()
    layer_objects = [o for o in view_layer.objects if is_bake_candidate(o)]
    if scope == "SELECTED":
        return [o for o in layer_objects if o.select_get(view_layer=view_layer)]
    if scope == "VISIBLE":
        rendered: set[int] = set()
        _render_enabled_objects(view_layer.layer_collection, rendered)
        return [o for o in layer_objects
                if o.session_uid in rendered and not o.hide_render
                and o.visible_get(view_layer=view_layer)]
    if collection is None:
        raise ValueError("scope 'COLLECTION' needs a collection")
    wanted = {o.session_uid for o in collection.all_objects}
    return [o for o in layer_objects if o.session_uid in wanted]
