# Blender side of bench/cycles_compare.sh: builds in Blender the scene that
# bench/cycles_export wrote (displaced mesh with flawforge's vertex normals,
# Principled BSDF, one sun per light, orthographic camera) and renders one
# image per light with Cycles on the CPU.
#
#   blender -b --factory-startup --python bench/cycles_scene.py -- \
#       --scene DIR --out DIR --spp N [--size PX] [--threads 2] [--seed 0]
#
# Writes OUT/light_NN.exr (linear float RGBA) and OUT/light_NN.npy (float32
# H×W×3 RGB, row 0 at the top, for /usr/bin/python3 without an EXR reader),
# and OUT/times.json: seconds of each bpy.ops.render.render() call (Cycles'
# scene sync, BVH build and path tracing; not Blender's start-up nor the file
# writes), and `cpu_s`, the CPU time of all of Blender's threads over the
# same calls (steadier than wall time on a loaded machine).
#
# What is set to match flawforge (docs/rendering.md, "Blender Cycles"):
#  - world black (no ambient), max bounces 0 (direct light only, as flawforge
#    with bounces: 0; --bounces N lets the part light itself), no light tree / no clamping, no adaptive sampling, no
#    denoising;
#  - pixel filter: box, 1 px wide (flawforge jitters uniformly over the pixel);
#  - sun: strength = irradiance on a surface facing it (W/m², as flawforge's
#    `irradiance`), angle 0 (a delta light), shadows on;
#  - camera: orthographic, ortho_scale = field_of_view_mm (1 Blender unit =
#    1 mm), pixel centres at (i + 0.5) / W of the frame, as flawforge's
#    u = (W - 1) / 2 principal point;
#  - Standard view transform, look None, exposure 0, gamma 1; EXR float 32.
#  - Principled BSDF (Blender 3.4: "v1"), distribution GGX (the 3.4 default;
#    not Multiscatter GGX), metallic / roughness / base colour from the
#    recipe, Specular = the recipe's specular_ior_level (F0 = 0.08 · s).
import argparse
import json
import math
import os
import sys
import time

import bpy
import numpy as np
from mathutils import Matrix, Vector


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    p = argparse.ArgumentParser(prog="cycles_scene.py")
    p.add_argument("--scene", required=True, help="folder written by cycles_export")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--spp", type=int, required=True, help="Cycles samples per pixel")
    p.add_argument("--size", type=int, default=0, help="image size (0: scene.json's)")
    p.add_argument("--threads", type=int, default=2, help="Cycles CPU threads")
    p.add_argument("--seed", type=int, default=0, help="Cycles sampling seed")
    p.add_argument("--lights", default="", help="comma-separated light indices (default: all)")
    p.add_argument("--bounces", type=int, default=0,
                   help="diffuse and glossy bounces (0: direct light only, as flawforge's bounces: 0)")
    return p.parse_args(argv)


def load_mesh(path):
    with open(path, "rb") as f:
        nv, nt = np.frombuffer(f.read(8), dtype="<i4")
        pos = np.frombuffer(f.read(12 * nv), dtype="<f4").reshape(nv, 3)
        nrm = np.frombuffer(f.read(12 * nv), dtype="<f4").reshape(nv, 3)
        tri = np.frombuffer(f.read(12 * nt), dtype="<i4").reshape(nt, 3)
    return pos, nrm, tri


def build_mesh(pos, nrm, tri):
    me = bpy.data.meshes.new("part")
    me.vertices.add(len(pos))
    me.vertices.foreach_set("co", pos.ravel())
    me.loops.add(3 * len(tri))
    me.loops.foreach_set("vertex_index", tri.astype(np.int32).ravel())
    me.polygons.add(len(tri))
    me.polygons.foreach_set("loop_start", np.arange(0, 3 * len(tri), 3, dtype=np.int32))
    me.polygons.foreach_set("loop_total", np.full(len(tri), 3, dtype=np.int32))
    me.polygons.foreach_set("use_smooth", np.ones(len(tri), dtype=bool))
    me.update()
    if me.validate(verbose=False):
        print("cycles_scene: mesh.validate() changed the mesh", file=sys.stderr)
    # flawforge's vertex normals, not Blender's own (angle-weighted ones
    # differ slightly): custom split normals need auto smooth in 3.4.
    me.use_auto_smooth = True
    me.auto_smooth_angle = math.pi
    me.normals_split_custom_set_from_vertices([tuple(n) for n in nrm])
    return me


def main():
    a = parse_args()
    with open(os.path.join(a.scene, "scene.json")) as f:
        sc = json.load(f)
    os.makedirs(a.out, exist_ok=True)
    size = a.size or sc["camera"]["size_px"]

    # Empty the factory scene (cube, light, camera).
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob, do_unlink=True)
    scene = bpy.context.scene

    pos, nrm, tri = load_mesh(os.path.join(a.scene, "mesh.bin"))
    part = bpy.data.objects.new("part", build_mesh(pos, nrm, tri))
    scene.collection.objects.link(part)

    mat = bpy.data.materials.new("metal")
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    m = sc["material"]
    bsdf.distribution = "GGX"
    bsdf.inputs["Base Color"].default_value = (*m["base_color"], 1.0)
    bsdf.inputs["Metallic"].default_value = m["metallic"]
    bsdf.inputs["Roughness"].default_value = m["roughness"]
    bsdf.inputs["Specular"].default_value = m["specular"]
    bsdf.inputs["IOR"].default_value = m["ior"]
    part.data.materials.append(mat)

    cam_data = bpy.data.cameras.new("camera")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = sc["camera"]["ortho_scale_mm"]
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.clip_start = 0.01
    cam_data.clip_end = 1.0e4
    cam = bpy.data.objects.new("camera", cam_data)
    eye = Vector(sc["camera"]["position_mm"])
    target = Vector(sc["camera"]["look_at_mm"])
    up = Vector(sc["camera"]["up"])
    z = (eye - target).normalized()  # Blender cameras look along their -Z
    x = up.cross(z).normalized()
    y = z.cross(x)
    cam.matrix_world = Matrix((
        (x[0], y[0], z[0], eye[0]),
        (x[1], y[1], z[1], eye[1]),
        (x[2], y[2], z[2], eye[2]),
        (0, 0, 0, 1)))
    scene.collection.objects.link(cam)
    scene.camera = cam

    world = bpy.data.worlds.new("black")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0, 0, 0, 1)
    bg.inputs["Strength"].default_value = 0.0
    scene.world = world

    suns = []
    for k, l in enumerate(sc["lights"]):
        irr = l["irradiance"]
        ld = bpy.data.lights.new(f"sun_{k:02d}", type="SUN")
        ld.energy = max(irr)
        ld.color = tuple(c / max(irr) for c in irr)
        ld.angle = 0.0
        ld.use_shadow = True
        ob = bpy.data.objects.new(f"sun_{k:02d}", ld)
        # A sun shines along its local -Z: point +Z toward the light.
        ob.rotation_mode = "QUATERNION"
        ob.rotation_quaternion = Vector((0, 0, 1)).rotation_difference(
            Vector(l["direction_world"]).normalized())
        ob.location = (0, 0, 50)
        scene.collection.objects.link(ob)
        suns.append(ob)

    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x = size
    r.resolution_y = size
    r.resolution_percentage = 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.threads_mode = "FIXED"
    r.threads = a.threads
    r.use_persistent_data = False
    r.film_transparent = False
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    r.image_settings.color_mode = "RGBA"
    r.image_settings.exr_codec = "ZIP"
    c = scene.cycles
    c.device = "CPU"
    c.samples = a.spp
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.seed = a.seed
    c.use_animated_seed = False
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    c.max_bounces = a.bounces
    c.diffuse_bounces = c.glossy_bounces = a.bounces
    c.transmission_bounces = 0
    c.volume_bounces = c.transparent_max_bounces = 0
    c.caustics_reflective = c.caustics_refractive = False
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.blur_glossy = 0.0
    if hasattr(c, "use_light_tree"):
        c.use_light_tree = False
    c.tile_size = 2048
    vs = scene.view_settings
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    scene.display_settings.display_device = "sRGB"
    scene.sequencer_colorspace_settings.name = "Linear"

    which = [int(i) for i in a.lights.split(",")] if a.lights else range(len(suns))
    times, cpu = {}, {}
    for k in which:
        for j, ob in enumerate(suns):
            ob.hide_render = j != k
        t0, c0 = time.perf_counter(), time.process_time()
        bpy.ops.render.render()
        times[f"light_{k:02d}"] = time.perf_counter() - t0
        cpu[f"light_{k:02d}"] = time.process_time() - c0
        exr = os.path.join(a.out, f"light_{k:02d}.exr")
        bpy.data.images["Render Result"].save_render(exr)
        img = bpy.data.images.load(exr)
        px = np.empty(size * size * 4, dtype=np.float32)
        img.pixels.foreach_get(px)
        bpy.data.images.remove(img)
        # Blender's pixel rows start at the bottom.
        rgb = px.reshape(size, size, 4)[::-1, :, :3]
        np.save(os.path.join(a.out, f"light_{k:02d}.npy"), np.ascontiguousarray(rgb))
        print(f"cycles light={k} size={size} spp={a.spp} threads={a.threads} "
              f"render_s={times[f'light_{k:02d}']:.3f} cpu_s={cpu[f'light_{k:02d}']:.3f}", flush=True)
    with open(os.path.join(a.out, "times.json"), "w") as f:
        json.dump({"size": size, "spp": a.spp, "threads": a.threads, "render_s": times,
                   "cpu_s": cpu}, f,
                  indent=1)


main()
