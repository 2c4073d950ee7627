"""Scene and object settings of Radiosity Bake (``scene.radiosity``, ``obj.radiosity``).

Every field of :class:`core.settings.BakeSettings` has a property of the same name here, so
``core_settings()`` is a plain copy; ``tests/test_operators.py`` checks that none is missing.
"""

from __future__ import annotations

import dataclasses

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core.settings import BakeSettings

_D = BakeSettings()  # defaults come from the core so the two never drift apart

DEFAULT_ATTRIBUTE_NAME = "RadiosityBake"
DEFAULT_COPIES_COLLECTION = "Radiosity Bake"

SCOPE_ITEMS = (
    ("VISIBLE", "Visible", "Every visible mesh in the view layer receives the bake. What "
     "casts shadows and bounces light is what a render shows, hidden in the viewport or not"),
    ("SELECTED", "Selected", "Only selected meshes receive the bake; everything a render "
     "shows still casts shadows and bounces light"),
    ("COLLECTION", "Collection", "Meshes of one collection receive the bake; everything a "
     "render shows still casts shadows and bounces light"),
)

OUTPUT_ITEMS = (
    ("ATTRIBUTE", "Color Attribute", "Store the light in a face-corner color attribute of "
     "each mesh"),
    ("COPIES", "Baked Copies", "Create new objects with the refined mesh and its lighting "
     "in a separate collection; the originals are not changed"),
)

DATA_TYPE_ITEMS = (
    ("FLOAT_COLOR", "Float", "32-bit float per channel, keeps values above 1 (HDR)"),
    ("BYTE_COLOR", "Byte", "8-bit per channel, sRGB encoded, clipped to 1 (smaller files, "
     "game engines)"),
)


def addon_package() -> str:
    """The add-on's top package name (``radiosity_addon`` or ``bl_ext.<repo>.radiosity_addon``)."""
    return __package__.rpartition(".")[0]


def addon_preferences(context=None):
    """The add-on preferences, or None when the add-on was registered by hand (tests, CLI)."""
    context = context or bpy.context
    addon = context.preferences.addons.get(addon_package())
    return addon.preferences if addon is not None else None


def _relight_changed(_group, context) -> None:
    """A Relight strength or tint changed: mix the layers into the output again."""
    from . import relight

    relight.on_change(context.scene)


class RadiosityRelightGroup(bpy.types.PropertyGroup):
    """One light group's layer of the last bake and how Relight mixes it in."""

    group: StringProperty(name="Light Group", description="The light group (empty: light "
                          "in no light group)")
    attribute: StringProperty(name="Layer", description="The attribute holding its light")
    strength: FloatProperty(
        name="Strength", description="Multiplies the group's light in the output attribute",
        default=1.0, min=0.0, soft_max=10.0, update=_relight_changed,
    )
    tint: FloatVectorProperty(
        name="Tint", description="Colour the group's light is multiplied by",
        subtype="COLOR", size=3, default=(1.0, 1.0, 1.0), min=0.0, soft_max=1.0,
        update=_relight_changed,
    )


class RadiosityBakeSettings(bpy.types.PropertyGroup):
    """Everything the Bake button uses, stored per scene."""

    # --- Quality ----------------------------------------------------------------------
    hemicube_resolution: IntProperty(
        name="Hemicube Resolution",
        description="Pixels along the edge of each shooter's view of the scene. Higher "
        "catches small and distant surfaces more reliably but is slower",
        default=_D.hemicube_resolution, min=8, soft_max=256, max=1024,
    )
    light_samples: IntProperty(
        name="Light Samples",
        description="Shadow rays per baked point towards the emissive surfaces and towards "
        "the lamp that lights it most; the other lamps get rays in proportion to what "
        "they give it. More gives smoother soft shadows",
        default=_D.light_samples, min=1, soft_max=2048, max=16384,
    )
    gather_rays: IntProperty(
        name="Gather Rays",
        description="Rays per baked point that collect bounced (indirect) light at the "
        "end. More removes blotches in the bounce light",
        default=_D.gather_rays, min=0, soft_max=2048, max=65536,
    )
    noise_threshold: FloatProperty(
        name="Noise Threshold",
        description="Adaptive sampling: a point stops taking rays once the noise of its "
        "light is below this share of it, so Light Samples and Gather Rays become the "
        "most a point takes and open, evenly lit surfaces take far fewer. A point whose "
        "bounce light is still noisy after a quarter of its rays is held to a "
        "threshold that grows with its rays. Lower is cleaner and slower; 0 = every "
        "point takes them all",
        default=_D.noise_threshold, min=0.0, max=1.0, soft_max=0.1, precision=4, step=0.1,
    )
    seed: IntProperty(
        name="Seed",
        description="Random seed for the sampling pattern; change it to get a different "
        "noise pattern",
        default=_D.seed, min=0,
    )
    threads: IntProperty(
        name="Threads",
        description="CPU threads to use (0 = all cores)",
        default=_D.threads, min=0, max=1024,
    )

    # --- Meshing ----------------------------------------------------------------------
    max_element_size: FloatProperty(
        name="Element Size",
        description="Longest edge of the pieces the surfaces are cut into for the lighting "
        "solution. Smaller captures finer shadows but is slower (0 = automatic, "
        "1/20 of the scene size)",
        default=_D.max_element_size, min=0.0, soft_max=10.0, subtype="DISTANCE",
        unit="LENGTH", precision=3,
    )
    max_patch_size: FloatProperty(
        name="Patch Size",
        description="Size of the groups of pieces that shoot light together. Larger is "
        "faster but less precise near emitters (0 = automatic, 4 × element size)",
        default=_D.max_patch_size, min=0.0, soft_max=40.0, subtype="DISTANCE",
        unit="LENGTH", precision=3,
    )
    min_element_size: FloatProperty(
        name="Min Element Size",
        description="Adaptive subdivision never cuts pieces smaller than this "
        "(0 = automatic, 1/8 of the element size)",
        default=_D.min_element_size, min=0.0, soft_max=1.0, subtype="DISTANCE",
        unit="LENGTH", precision=4,
    )
    adaptive_threshold: FloatProperty(
        name="Subdivision Threshold",
        description="How different the light on neighbouring pieces may be before they "
        "are cut finer. Lower gives crisper shadow edges and more geometry",
        default=_D.adaptive_threshold, min=0.0, max=10.0, soft_max=1.0, subtype="FACTOR",
        precision=3,
    )
    refinement_passes: IntProperty(
        name="Refinement Passes",
        description="Rounds of solve, subdivide where the light changes, solve again "
        "(0 = no adaptive subdivision)",
        default=_D.refinement_passes, min=0, soft_max=5, max=20,
    )
    element_budget: IntProperty(
        name="Max Elements",
        description="Upper limit on the number of pieces, protects against runaway "
        "subdivision (0 = automatic: 200,000, or twice the scene's triangles where it has "
        "more)",
        default=_D.element_budget, min=0, soft_max=2_000_000,
    )
    crease_angle: FloatProperty(
        name="Crease Angle",
        description="Corners whose shading normals differ by more than this keep separate "
        "colors per face. The default (1°) follows the mesh's shading: smooth faces blend, "
        "flat faces and sharp edges keep their own color, as Blender shows them. Raise it "
        "to blend flat-shaded facets",
        default=_D.crease_angle, min=0.0, max=3.14159265, subtype="ANGLE",
    )

    # --- Convergence ------------------------------------------------------------------
    convergence: FloatProperty(
        name="Convergence",
        description="Stop when the light not yet distributed falls below this fraction of "
        "the emitted light. Lower is more accurate and slower",
        default=_D.convergence, min=0.0, max=1.0, soft_min=1e-5, precision=5, step=0.01,
    )
    max_shots: IntProperty(
        name="Max Shots",
        description="Stop after this many shooting steps (0 = no limit)",
        default=_D.max_shots, min=0,
    )
    time_limit: FloatProperty(
        name="Time Limit",
        description="Stop shooting after this many seconds and use what was found so far "
        "(0 = no limit)",
        default=_D.time_limit, min=0.0, soft_max=3600.0, subtype="TIME_ABSOLUTE",
        unit="TIME_ABSOLUTE",
    )
    smoothing_passes: IntProperty(
        name="Bounce Smoothing",
        description="Pool bounced light between neighbouring vertices of dense meshes, this "
        "many times (0 = off). Never blurs shadows from lights; stops near contacts",
        default=_D.smoothing_passes, min=0, soft_max=8, max=64,
    )
    smoothing_radius: FloatProperty(
        name="Smoothing Reach",
        description="How far bounced light is pooled, as a fraction of the distance to the "
        "surfaces a vertex sees",
        default=_D.smoothing_radius, min=0.0, soft_max=1.0, max=10.0, subtype="FACTOR",
    )

    # --- Scope and sources --------------------------------------------------------------
    scope: EnumProperty(
        name="Bake", description="Which objects receive the bake (what casts shadows and "
        "bounces light is what a render shows: only Disable in Renders takes an object out)",
        items=SCOPE_ITEMS,
        default="VISIBLE",
    )
    collection: PointerProperty(
        name="Collection", description="Collection whose meshes receive the bake",
        type=bpy.types.Collection,
    )
    include_lights: BoolProperty(
        name="Lights",
        description="Use the scene's lamps (point, spot, sun, area) as light sources "
        "besides emissive materials",
        default=True,
    )
    include_world: BoolProperty(
        name="World",
        description="Light the scene with the world as Cycles does: its color, an HDRI, "
        "a Sky Texture or any other world shader (a sun in it casts shadows)",
        default=True,
    )

    # --- Output -----------------------------------------------------------------------
    output_mode: EnumProperty(
        name="Output", description="Where the baked light goes", items=OUTPUT_ITEMS,
        default="ATTRIBUTE",
    )
    attribute_name: StringProperty(
        name="Attribute",
        description="Name of the color attribute that holds the baked light",
        default=DEFAULT_ATTRIBUTE_NAME, maxlen=63,
    )
    data_type: EnumProperty(
        name="Data Type", description="Precision of the color attribute",
        items=DATA_TYPE_ITEMS, default="FLOAT_COLOR",
    )
    byte_dither: BoolProperty(
        name="Dither",
        description="Byte data: move each value by up to half an 8-bit step (a fixed "
        "pattern over the vertices) so that smooth gradients do not band",
        default=True,
    )
    exposure: FloatProperty(
        name="Exposure",
        description="Brighten or darken the stored light, in stops (each +1 doubles it)",
        default=0.0, soft_min=-10.0, soft_max=10.0, step=10, precision=2,
    )
    copies_collection: StringProperty(
        name="Copies Collection",
        description="Collection that receives the baked copies (replaced on every bake)",
        default=DEFAULT_COPIES_COLLECTION, maxlen=63,
    )
    copies_topology: EnumProperty(
        name="Copy Mesh",
        description="What a baked copy is made of",
        items=(
            ("AUTO", "Automatic", "The object's own mesh for the copies an object needs "
             "(instances, shared meshes, modifiers); the refined mesh with Output: Baked "
             "Copies"),
            ("SOURCE", "Object's Mesh", "The object's own faces, UV maps and materials "
             "(modifiers applied), with the bake as a corner color attribute"),
            ("REFINED", "Refined Mesh", "The finer mesh the bake was solved on: sharper "
             "light detail, new faces, no UV maps"),
        ),
        default="AUTO",
    )
    preview_material: BoolProperty(
        name="Preview Material",
        description="Output: Baked Copies: show the copies with an emission material that "
        "shows the baked light in Material Preview and Rendered mode, on top of their own "
        "(object-linked slots; the mesh keeps its materials)",
        default=False,
    )

    # --- Passes (each into its own attribute: <Attribute>_Light, ...) ------------------
    pass_light: BoolProperty(
        name="Light",
        description="The light that reaches the surface without its own color (what a "
        "white surface would show): multiply it by the surface's texture in a game "
        "shader. Attribute <Attribute>_Light",
        default=False,
    )
    pass_direct: BoolProperty(
        name="Direct",
        description="Surface color × the light straight from lamps, emitters and the "
        "world. Attribute <Attribute>_Direct",
        default=False,
    )
    pass_indirect: BoolProperty(
        name="Indirect",
        description="Surface color × the light bounced off other surfaces (emission + "
        "Direct + Indirect = the bake). Attribute <Attribute>_Indirect",
        default=False,
    )
    pass_rays: BoolProperty(
        name="Rays",
        description="The share of Light Samples (red) and Gather Rays (green) adaptive "
        "sampling spent at each point, and their mean (blue); 1 = all of them: shows where "
        "the bake worked hardest. Attribute <Attribute>_Rays",
        default=False,
    )
    pass_ao: BoolProperty(
        name="Ambient Occlusion",
        description="The open share of the hemisphere above each point, within the AO "
        "distance. Attribute <Attribute>_AO",
        default=False,
    )
    light_groups: BoolProperty(
        name="Light Groups",
        description="One layer per light group: the light of each of the view layer's "
        "light groups (Object and World ▸ Light Group) in <Attribute>_LG_<group>, light "
        "in no group in <Attribute>_LG_; they add up to the bake, and Relight mixes them "
        "without baking again. A bake per group",
        default=False,
    )
    relight_attribute: StringProperty(
        name="Relight Attribute",
        description="The output attribute the last light group bake's layers belong to",
    )
    relight_groups: CollectionProperty(type=RadiosityRelightGroup)
    ao_distance: FloatProperty(
        name="AO Distance",
        description="How far ambient occlusion looks (0 = the world's Ambient Occlusion "
        "distance, as Cycles)",
        default=_D.ao_distance, min=0.0, soft_max=100.0, subtype="DISTANCE", unit="LENGTH",
    )
    ao_rays: IntProperty(
        name="AO Rays",
        description="Rays from each baked point for ambient occlusion",
        default=_D.ao_rays, min=1, soft_max=4096,
    )


def core_settings(props: RadiosityBakeSettings) -> BakeSettings:
    """The core's settings from the scene's panel, copied field by field."""
    values = {}
    for f in dataclasses.fields(BakeSettings):
        if hasattr(props, f.name):
            value = getattr(props, f.name)
            if isinstance(value, float):  # stored as float32: 0.15 -> 0.15000000596
                value = float(f"{value:.7g}")
            values[f.name] = type(getattr(_D, f.name))(value)
    return BakeSettings(**values)


def set_core_settings(props: RadiosityBakeSettings, settings: BakeSettings) -> None:
    """Write the core's ``settings`` into the scene's panel."""
    for f in dataclasses.fields(BakeSettings):
        if hasattr(props, f.name):
            setattr(props, f.name, getattr(settings, f.name))


# The property groups hold no functions: with a callable in a PropertyGroup class, the
# bpy 4.2 module crashes at interpreter exit (after a bake has already been saved).
class RadiosityObjectSettings(bpy.types.PropertyGroup):
    """How one object takes part in the bake (read by ``extract.object_flag``)."""

    contributes_light: BoolProperty(
        name="Bounces Light",
        description="Light reflected by this object brightens the others. Off: light that "
        "reaches it stops there (its own emission still counts)",
        default=True,
    )
    casts_shadows: BoolProperty(
        name="Casts Shadows",
        description="The object blocks light for the others",
        default=True,
    )
    receives_bake: BoolProperty(
        name="Receives Bake",
        description="The object gets baked colors (when it is in the bake scope). Off: it "
        "only takes part as a light source or blocker",
        default=True,
    )
    two_sided: EnumProperty(
        name="Two-Sided",
        description="Whether the back of the faces reflects light too",
        items=(
            ("AUTO", "Automatic", "Open meshes (planes, leaves) are two-sided, closed ones "
             "are not"),
            ("ON", "Two-Sided", "Both sides of every face reflect and receive light"),
            ("OFF", "Front Only", "Only the front side (where the normal points) takes part"),
        ),
        default="AUTO",
    )


class RadiosityPreferences(bpy.types.AddonPreferences):
    bl_idname = ""  # set to the add-on package in register()

    live_preview: BoolProperty(
        name="Live Preview",
        description="Show the partial solution in the viewport while baking",
        default=True,
    )
    preview_interval: FloatProperty(
        name="Preview Interval",
        description="Seconds between viewport preview updates while baking",
        default=0.25, min=0.05, max=10.0, subtype="TIME_ABSOLUTE", unit="TIME_ABSOLUTE",
    )

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "live_preview")
        row = layout.row()
        row.active = self.live_preview
        row.prop(self, "preview_interval")


CLASSES = (RadiosityRelightGroup, RadiosityBakeSettings, RadiosityObjectSettings,
           RadiosityPreferences)


def register() -> None:
    RadiosityPreferences.bl_idname = addon_package()
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.radiosity = PointerProperty(type=RadiosityBakeSettings)
    bpy.types.Object.radiosity = PointerProperty(type=RadiosityObjectSettings)


def unregister() -> None:
    for owner in (bpy.types.Object, bpy.types.Scene):
        if hasattr(owner, "radiosity"):
            del owner.radiosity
    for cls in reversed(CLASSES):
        if cls.is_registered:
            bpy.utils.unregister_class(cls)
