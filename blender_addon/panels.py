"""The panels: the Image Editor's sidebar tab and the render properties' post-processing."""

import bpy

from . import properties
from .operators import IMAGE_OT_vitrail_stained_glass
from .vitrail.schema import GROUP_TITLES

__all__ = ["IMAGE_PT_vitrail_stained_glass", "RENDER_PT_vitrail_stained_glass"]


def draw_parameters(layout, settings, groups, extra=None) -> None:
    """The schema's parameters of ``groups``, one collapsible section per group, with the
    ``extra`` settings ``{group: [name, ...]}`` after a group's parameters."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    for group, names in properties.parameters_by_group().items():
        if group not in groups:
            continue
        header, body = layout.panel(f"vitrail_{group}", default_closed=group == "run")
        header.label(text=GROUP_TITLES[group])  # the schema's title, as in every host
        if body is not None:
            for name in names + (extra or {}).get(group, []):
                body.prop(settings, name)


class IMAGE_PT_vitrail_stained_glass(bpy.types.Panel):
    """Image Editor > Sidebar > Vitrail: the settings, and the button that runs them."""

    bl_space_type = "IMAGE_EDITOR"
    bl_region_type = "UI"
    bl_category = "Vitrail"
    bl_label = "Stained Glass"

    def draw(self, context):
        settings = context.scene.vitrail
        layout = self.layout
        column = layout.column()
        column.enabled = context.space_data.image is not None
        button = column.operator(IMAGE_OT_vitrail_stained_glass.bl_idname, icon="PLAY")
        properties.copy_parameters(settings, button)
        button.replace_source = settings.replace_source
        button.density_image = settings.density_image.name if settings.density_image else ""
        layout.prop(settings, "replace_source")
        groups = {"pattern", "effects", "run"}
        draw_parameters(layout, settings, groups, extra={"pattern": ["density_image"]})


class RENDER_PT_vitrail_stained_glass(bpy.types.Panel):
    """Render properties > Stained Glass: post-process every frame written to disk."""

    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_label = "Stained Glass"
    bl_options = {"DEFAULT_CLOSED"}

    def draw_header(self, context):
        self.layout.prop(context.scene.vitrail, "use_render", text="")

    def draw(self, context):
        settings = context.scene.vitrail
        layout = self.layout
        layout.active = settings.use_render
        layout.label(text="Applies to the frames Blender writes to disk", icon="INFO")
        draw_parameters(layout, settings, {"pattern", "effects", "animation", "run"})
