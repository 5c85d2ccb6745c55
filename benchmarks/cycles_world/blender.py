"""The meshes of :mod:`benchmarks.cycles_world.plant` and :mod:`~benchmarks.cycles_world.greenhouse` as a Blender
scene, rendered by Cycles on the CPU (``bpy``, the optional ``worlds`` extra).

Materials are physically based (Principled BSDF): fruit glossy (roughness 0.22, a clear coat) with a little
subsurface scattering; leaflets a mix of a rough diffuse-glossy blade and a translucent one (light through the
leaf); concrete, painted steel, black plastic, soil; the roof glass is transparent to shadow rays (sunlight
reaches the floor). Light: a sun lamp of angular size ``sun_angle_deg`` (soft shadows) and a physical sky.

Per view one render: the photo (``samples`` paths per pixel, OpenImageDenoise). The truth of the same view (mask,
depth) is ray cast from the same meshes (:mod:`benchmarks.cycles_world.truth_rays`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List

import numpy as np

from benchmarks.cycles_world.plant import Mesh
from tomato_nerf.synth.lighting import srgb_to_linear

try:  # the optional ``worlds`` extra
    import bpy
    import mathutils
except ImportError:  # pragma: no cover - the caller says what to install
    bpy = None


@dataclass(frozen=True)
class RenderOptions:
    samples: int = 48
    """Paths per pixel of a photo (denoised)."""
    sun_elevation_deg: float = 48.0
    sun_azimuth_deg: float = 35.0
    sun_angle_deg: float = 2.5
    """Angular diameter of the sun: the width of the shadows' penumbra."""
    sun_strength: float = 3.0
    sky_strength: float = 0.35
    exposure: float = -0.3
    """Film exposure (stops) before the sRGB transfer."""
    threads: int = 0
    """Render threads (0: every core)."""


def require_bpy() -> None:
    if bpy is None:
        raise SystemExit("error: the Cycles world needs Blender's bpy -- pip install -e '.[worlds]' (bpy 5.0.1, "
                         "CPython 3.11)")


def linear(colour) -> tuple:
    """sRGB albedo in [0, 1] -> the linear value Blender's colour inputs take."""
    return tuple(float(c) for c in srgb_to_linear(np.asarray(colour, dtype=float)))


def _principled(name: str, colour, roughness: float, **inputs):
    """A Principled BSDF material of sRGB albedo ``colour``."""
    colour = linear(colour)
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    bsdf = material.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    for key, value in inputs.items():
        bsdf.inputs[key].default_value = value
    return material, bsdf


def _noise_tint(material, bsdf, colour, scale: float, amount: float) -> None:
    """Base colour varied by a noise texture: ``colour * (1 - amount / 2 + amount * noise)`` (sRGB ``colour``)."""
    colour = linear(colour)
    nodes, links = material.node_tree.nodes, material.node_tree.links
    noise = nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = scale
    ramp = nodes.new("ShaderNodeValToRGB")
    low = [c * (1 - amount / 2) for c in colour]
    high = [min(1.0, c * (1 + amount / 2)) for c in colour]
    ramp.color_ramp.elements[0].color = (*low, 1.0)
    ramp.color_ramp.elements[1].color = (*high, 1.0)
    links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])


def _leaf_material(name: str, colour):
    """A leaf blade: 70 % Principled (roughness 0.45), 30 % translucent (light through the blade)."""
    material, bsdf = _principled(name, colour, 0.45)
    _noise_tint(material, bsdf, colour, 40.0, 0.35)
    nodes, links = material.node_tree.nodes, material.node_tree.links
    translucent = nodes.new("ShaderNodeBsdfTranslucent")
    translucent.inputs["Color"].default_value = (*linear((colour[0] * 1.1, min(1.0, colour[1] * 1.4), colour[2])), 1.0)
    mix = nodes.new("ShaderNodeMixShader")
    mix.inputs["Fac"].default_value = 0.3
    output = nodes["Material Output"]
    links.new(bsdf.outputs["BSDF"], mix.inputs[1])
    links.new(translucent.outputs["BSDF"], mix.inputs[2])
    links.new(mix.outputs["Shader"], output.inputs["Surface"])
    return material


def _glass_material():
    """Roof glass: transparent to every ray, with a faint reflection for camera rays."""
    material = bpy.data.materials.new("glass")
    material.use_nodes = True
    nodes, links = material.node_tree.nodes, material.node_tree.links
    nodes.remove(nodes["Principled BSDF"])
    transparent = nodes.new("ShaderNodeBsdfTransparent")
    glossy = nodes.new("ShaderNodeBsdfGlossy")
    glossy.inputs["Roughness"].default_value = 0.02
    mix = nodes.new("ShaderNodeMixShader")
    mix.inputs["Fac"].default_value = 0.06
    links.new(transparent.outputs["BSDF"], mix.inputs[1])
    links.new(glossy.outputs["BSDF"], mix.inputs[2])
    links.new(mix.outputs["Shader"], nodes["Material Output"].inputs["Surface"])
    return material


def _image_material(name: str, page: np.ndarray):
    """A printed sheet: a diffuse paper whose albedo is ``page`` (uint8 grey, 255 = paper at albedo 0.86)."""
    height, width = page.shape
    image = bpy.data.images.new(name, width, height, alpha=False)
    grey = 0.02 + (page[::-1].astype(np.float32) / 255.0) * 0.84
    rgba = np.stack([grey, grey, grey, np.ones_like(grey)], axis=-1).ravel()
    image.colorspace_settings.name = "Non-Color"  # before the pixels: changing it reloads the buffer
    image.pixels.foreach_set(rgba)
    image.update()
    image.pack()
    material, bsdf = _principled(name, (0.8, 0.8, 0.8), 0.6)
    texture = material.node_tree.nodes.new("ShaderNodeTexImage")
    texture.image = image
    texture.interpolation = "Closest"
    material.node_tree.links.new(texture.outputs["Color"], bsdf.inputs["Base Color"])
    return material


def materials(fruit_colours: Dict[str, tuple], pages: Dict[str, np.ndarray]) -> Dict[str, object]:
    """Every material by name (fruit: one per fruit, its own body colour; markers: one per printed page)."""
    made = {
        "stem": _principled("stem", (0.22, 0.38, 0.13), 0.55, **{"Sheen Weight": 0.3})[0],
        "calyx": _principled("calyx", (0.18, 0.36, 0.1), 0.5)[0],
        "leaf": _leaf_material("leaf", (0.13, 0.3, 0.07)),
        "pot": _principled("pot", (0.03, 0.03, 0.03), 0.4)[0],
        "soil": _principled("soil", (0.12, 0.08, 0.05), 0.95)[0],
        "pipe": _principled("pipe", (0.75, 0.75, 0.72), 0.3, **{"Metallic": 0.6})[0],
        "metal": _principled("metal", (0.6, 0.62, 0.64), 0.35, **{"Metallic": 0.9})[0],
        "glass": _glass_material(),
    }
    floor, bsdf = _principled("floor", (0.42, 0.4, 0.36), 0.85)
    _noise_tint(floor, bsdf, (0.42, 0.4, 0.36), 6.0, 0.5)
    made["floor"] = floor
    for name, colour in fruit_colours.items():
        material, bsdf = _principled(name, colour, 0.22, **{"Subsurface Weight": 0.08, "Coat Weight": 0.3,
                                                              "Subsurface Radius": (0.004, 0.002, 0.001)})
        _noise_tint(material, bsdf, colour, 120.0, 0.12)
        made[name] = material
    for name, page in pages.items():
        made[name] = _image_material(name, page)
    return made


def build_scene(meshes: List[Mesh], options: RenderOptions, pages: Dict[str, np.ndarray] = {},
                uvs: Dict[str, np.ndarray] = {}) -> None:
    """A fresh Blender scene holding ``meshes`` (target plant: pass index 1), the sun and the sky.

    ``pages``: printed sheets' images by mesh name; ``uvs``: their corner UVs (one per vertex of a quad)."""
    require_bpy()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    fruit_colours = {m.name: m.colour for m in meshes if m.material == "fruit"}
    made = materials(fruit_colours, pages)
    for mesh in meshes:
        data = bpy.data.meshes.new(mesh.name)
        data.from_pydata(mesh.vertices.tolist(), [], mesh.faces.tolist())
        data.update()
        if mesh.material in ("fruit", "stem", "pipe"):
            data.shade_smooth()
        if mesh.name in uvs:
            layer = data.uv_layers.new(name="UVMap")
            for loop in data.loops:
                layer.data[loop.index].uv = tuple(uvs[mesh.name][loop.vertex_index])
        key = mesh.name if mesh.material == "fruit" or mesh.name in pages else mesh.material
        data.materials.append(made[key])
        obj = bpy.data.objects.new(mesh.name, data)
        obj.pass_index = 1 if mesh.target else 0
        scene.collection.objects.link(obj)
    sun = bpy.data.lights.new("sun", "SUN")
    sun.energy = options.sun_strength
    sun.angle = math.radians(options.sun_angle_deg)
    sun_object = bpy.data.objects.new("sun", sun)
    sun_object.rotation_euler = (math.radians(90 - options.sun_elevation_deg), 0.0, math.radians(options.sun_azimuth_deg + 90))
    scene.collection.objects.link(sun_object)
    world = bpy.data.worlds.new("sky")
    world.use_nodes = True
    sky = world.node_tree.nodes.new("ShaderNodeTexSky")
    for sky_type in ("MULTIPLE_SCATTERING", "NISHITA", "HOSEK_WILKIE"):
        try:
            sky.sky_type = sky_type
            break
        except TypeError:
            continue
    if hasattr(sky, "sun_elevation"):
        sky.sun_elevation = math.radians(options.sun_elevation_deg)
        sky.sun_rotation = math.radians(options.sun_azimuth_deg)
    if hasattr(sky, "sun_disc"):
        sky.sun_disc = False  # the sun lamp is the sun
    background = world.node_tree.nodes["Background"]
    background.inputs["Strength"].default_value = options.sky_strength
    world.node_tree.links.new(sky.outputs["Color"], background.inputs["Color"])
    scene.world = world
    camera = bpy.data.cameras.new("phone")
    camera_object = bpy.data.objects.new("phone", camera)
    scene.collection.objects.link(camera_object)
    scene.camera = camera_object
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.render.use_persistent_data = True  # the BVH is built once, not per view
    if options.threads:
        scene.render.threads_mode = "FIXED"
        scene.render.threads = options.threads


def animate_camera(c2ws: List[np.ndarray], shutter: float) -> None:
    """Key the phone at pose ``k`` on frame ``k + 1`` (quaternions kept on one hemisphere) and turn on Cycles'
    motion blur over ``shutter`` of a frame: each view then shows the phone's motion while its shutter is open."""
    scene = bpy.context.scene
    camera = scene.camera
    camera.rotation_mode = "QUATERNION"
    previous = None
    for k, c2w in enumerate(c2ws):
        matrix = mathutils.Matrix(np.asarray(c2w, dtype=float).tolist())
        location, rotation, _ = matrix.decompose()
        if previous is not None and rotation.dot(previous) < 0:
            rotation.negate()
        camera.location, camera.rotation_quaternion, previous = location, rotation, rotation
        camera.keyframe_insert("location", frame=k + 1)
        camera.keyframe_insert("rotation_quaternion", frame=k + 1)
    scene.frame_start, scene.frame_end = 1, len(c2ws)
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = shutter


def set_camera(c2w: np.ndarray, width: int, height: int, fx: float, frame: int = 0) -> None:
    """The phone at ``c2w`` (OpenGL camera-to-world, as Blender's cameras: -z forward, +y up), focal ``fx`` px;
    ``frame`` > 0: at frame ``frame`` of the keyed path (:func:`animate_camera`) instead."""
    scene = bpy.context.scene
    camera = scene.camera
    if frame:
        scene.frame_set(frame)
    else:
        camera.matrix_world = mathutils.Matrix(np.asarray(c2w, dtype=float).tolist())
    camera.data.sensor_fit = "HORIZONTAL"
    camera.data.sensor_width = 36.0
    camera.data.lens = fx / width * 36.0
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100


def render_photo(path: Path, options: RenderOptions) -> None:
    """The photo of the current camera, an 8-bit sRGB PNG (the standard sRGB transfer, as a phone's JPEG)."""
    scene = bpy.context.scene
    scene.cycles.samples = options.samples
    scene.cycles.use_denoising = True
    scene.cycles.max_bounces = 6
    scene.cycles.filter_width = 1.5
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.exposure = options.exposure
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
