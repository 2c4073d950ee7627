"""Radiosity Bake: bake diffuse global illumination (radiosity) into mesh color attributes.

Blender extension entry point. ``bpy`` and the Blender-side modules are imported inside
``register()`` so that ``radiosity_addon.core`` stays importable (and testable) without
Blender. The manifest (blender_manifest.toml) replaces ``bl_info``.
"""

_cli_handle = None
_registered_modules = []


def _modules():
    from .blender import export, operators, panels, properties, relight

    return (properties, operators, relight, panels, export)


def register():
    global _cli_handle
    import bpy

    if _registered_modules:  # registered twice without unregister: start clean
        unregister()
    try:
        for module in _modules():
            _registered_modules.append(module)  # before: a half-registered one is undone
            module.register()
        if hasattr(bpy.utils, "register_cli_command"):  # Blender 4.2+
            from .blender import cli

            _cli_handle = bpy.utils.register_cli_command(cli.NAME, cli.blender_command)
    except Exception:
        unregister()
        raise


def unregister():
    global _cli_handle
    import bpy

    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    while _registered_modules:
        _registered_modules.pop().unregister()
