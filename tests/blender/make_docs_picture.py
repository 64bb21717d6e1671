"""Render README.md's Blender picture (docs/images/blender.png) in headless Blender.

    python tests/blender/make_docs_picture.py ZIP docs/images/blender.png

A small Cycles scene (Suzanne on a floor, two lights) rendered twice: as Cycles wrote it,
and with "Stained glass the render" on; the picture puts the two side by side.
"""

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import blender_session  # noqa: E402  (must come first: it sets Blender up)

bpy, _ = blender_session.start()
import numpy as np  # noqa: E402

WIDTH, HEIGHT = 480, 320


def material(name: str, colour, roughness=0.4):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    return mat


def scene_setup(scene) -> None:
    for obj in list(bpy.data.objects):
        if obj.type == "MESH":
            bpy.data.objects.remove(obj)
    bpy.ops.mesh.primitive_monkey_add(size=1.6, location=(0, 0, 1.0), rotation=(0.3, 0, 0.5))
    monkey = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    monkey.modifiers.new("smooth", "SUBSURF").levels = 2
    monkey.data.materials.append(material("glass red", (0.8, 0.12, 0.05)))
    bpy.ops.mesh.primitive_plane_add(size=20)
    bpy.context.active_object.data.materials.append(material("floor", (0.1, 0.25, 0.6), 0.8))
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.6, location=(1.8, 0.8, 0.6))
    bpy.ops.object.shade_smooth()
    bpy.context.active_object.data.materials.append(material("gold", (0.9, 0.65, 0.1), 0.2))
    bpy.ops.mesh.primitive_cube_add(size=0.9, location=(-1.9, 0.6, 0.45), rotation=(0, 0, 0.6))
    bpy.context.active_object.data.materials.append(material("green", (0.1, 0.6, 0.2)))
    camera = scene.camera
    camera.location = (0.0, -7.5, 3.2)
    camera.rotation_euler = (1.2, 0.0, 0.0)
    light = bpy.data.objects["Light"]
    light.location = (3.0, -3.0, 5.0)
    light.data.energy = 1500
    world = scene.world
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.35, 0.4, 0.5, 1)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 48
    scene.render.resolution_x, scene.render.resolution_y = WIDTH, HEIGHT
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"


def render_still(scene, path: Path, *, stained: bool) -> np.ndarray:
    scene.vitrail.use_render = stained
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path), check_existing=False)
    buffer = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(buffer)
    bpy.data.images.remove(image)
    return buffer.reshape(HEIGHT, WIDTH, 4)


def main() -> int:
    zip_path, target = sys.argv[1], Path(sys.argv[2])
    blender_session.install(bpy, zip_path)
    scene = bpy.context.scene
    scene_setup(scene)
    settings = scene.vitrail
    settings.cell_size = 14.0
    settings.lead_width = 1.5
    work = Path(tempfile.mkdtemp(prefix="vitrail-picture-"))
    plain = render_still(scene, work / "plain.png", stained=False)
    stained = render_still(scene, work / "stained.png", stained=True)
    gap = np.ones((HEIGHT, 8, 4), np.float32)
    both = np.concatenate([plain, gap, stained], axis=1)  # rows bottom-up, like Blender's
    picture = bpy.data.images.new("picture", both.shape[1], HEIGHT)
    picture.pixels.foreach_set(np.ascontiguousarray(both).reshape(-1))
    target.parent.mkdir(parents=True, exist_ok=True)
    picture.file_format = "PNG"
    picture.save(filepath=str(target.resolve()))
    print(f"wrote {target}", flush=True)
    return 0


if __name__ == "__main__":
    blender_session.exit(main())
