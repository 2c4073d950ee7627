"""Reading shader node trees as Cycles renders them: which output, what feeds a socket,
whether the tree is used at all (materials, worlds and lights alike)."""

from __future__ import annotations


class Unsupported(Exception):
    """A node tree piece we cannot reduce to diffuse albedo + emission."""


def all_nodes(tree, depth: int = 0):
    """Every node of ``tree`` and, depth first, of the groups inside it (16 levels at
    most: a group cannot contain itself, but a broken file might)."""
    for node in tree.nodes:
        yield node
        sub = getattr(node, "node_tree", None)
        if sub is not None and depth < 16:
            yield from all_nodes(sub, depth + 1)


def linked_from(socket):
    """The output socket feeding ``socket`` (through reroutes), or None if unlinked."""
    seen = 0
    while socket.is_linked and seen < 64:
        links = [lk for lk in socket.links if not lk.is_muted and lk.is_valid]
        if not links:
            return None
        out = links[0].from_socket
        node = out.node
        if node.bl_idname == "NodeReroute":
            socket = node.inputs[0]
            seen += 1
            continue
        return out
    return None


def nodes_always_on(idblock) -> bool:
    """Whether ``idblock``'s type always renders from its node tree: ``use_nodes`` is
    deprecated and reads True (materials and worlds from Blender 5.0, lights from 5.1).
    Asked of RNA, so the flag itself is never read where it only warns."""
    prop = type(idblock).bl_rna.properties.get("use_nodes")
    return prop is None or bool(getattr(prop, "is_deprecated", False))


def uses_nodes(idblock) -> bool:
    """Whether Cycles renders ``idblock`` (material/world/light) from its node tree."""
    if idblock.node_tree is None:
        return False
    return nodes_always_on(idblock) or bool(idblock.use_nodes)


def enable_nodes(idblock):
    """Give ``idblock`` a node tree that Cycles renders; returns the tree."""
    if not nodes_always_on(idblock) or idblock.node_tree is None:
        idblock.use_nodes = True
    return idblock.node_tree


def active_output(node_tree, idname: str = "ShaderNodeOutputMaterial"):
    """The output node Cycles renders: the active one among targets ALL/CYCLES."""
    outs = [n for n in node_tree.nodes if n.bl_idname == idname and n.target in ("ALL", "CYCLES")]
    for n in outs:
        if n.is_active_output:
            return n
    return outs[0] if outs else None
