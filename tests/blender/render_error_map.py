# SPDX-License-Identifier: MIT
# Runs inside Blender: imports a `skinffd export --error-map` file with
# Blender's glTF importer and renders its vertex colours (COLOR_0) with
# Cycles on the CPU, unlit (an emission shader, the Standard view
# transform), so the picture's colours are the file's error scale.
#
#   -- EXPORT.glb OUT.png [POSE_SECONDS]
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import numpy_aliases  # noqa: E402,F401  (before the importer loads)

import bpy  # noqa: E402
from mathutils import Vector  # noqa: E402

args = sys.argv[sys.argv.index("--") + 1:]
export, out = args[0], args[1]
seconds = float(args[2]) if len(args) > 2 else 0.0
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=export)
scene = bpy.context.scene
scene.frame_set(round(seconds * scene.render.fps))
mesh = next(o for o in bpy.data.objects if o.type == "MESH")
if "COLOR_0" not in mesh.data.attributes and "Col" not in mesh.data.attributes:
    print(f"{export}: Blender imported no vertex colours: {list(mesh.data.attributes.keys())}")
    sys.exit(1)
name = "COLOR_0" if "COLOR_0" in mesh.data.attributes else "Col"

material = bpy.data.materials.new("error map")
material.use_nodes = True
nodes, links = material.node_tree.nodes, material.node_tree.links
nodes.clear()
attribute = nodes.new("ShaderNodeAttribute")
attribute.attribute_name = name
emission = nodes.new("ShaderNodeEmission")
output = nodes.new("ShaderNodeOutputMaterial")
links.new(attribute.outputs["Color"], emission.inputs["Color"])
links.new(emission.outputs["Emission"], output.inputs["Surface"])
mesh.data.materials.clear()
mesh.data.materials.append(material)

# Frame the deformed mesh from the front (glTF +Z, Blender -Y) with an
# orthographic camera.
depsgraph = bpy.context.evaluated_depsgraph_get()
evaluated = mesh.evaluated_get(depsgraph)
points = [evaluated.matrix_world @ v.co for v in evaluated.to_mesh().vertices]
low = Vector([min(p[i] for p in points) for i in range(3)])
high = Vector([max(p[i] for p in points) for i in range(3)])
centre, size = (low + high) / 2, high - low
camera_data = bpy.data.cameras.new("camera")
camera_data.type = "ORTHO"
camera_data.ortho_scale = max(size.x, size.z) * 1.15
camera = bpy.data.objects.new("camera", camera_data)
scene.collection.objects.link(camera)
camera.location = (centre.x, centre.y - 10 * max(size), centre.z)
camera.rotation_euler = (1.5707963, 0, 0)
scene.camera = camera
world = bpy.data.worlds.new("world")
world.color = (1, 1, 1)
scene.world = world
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = 8
scene.cycles.use_denoising = False
scene.view_settings.view_transform = "Standard"
aspect = size.x / max(size.z, 1e-9)  # width over height, as the camera sees it
scene.render.resolution_x, scene.render.resolution_y = (900, max(int(900 / aspect), 200)) if aspect >= 1 else (
    max(int(900 * aspect), 200), 900)
scene.render.film_transparent = False
scene.render.filepath = out
bpy.ops.render.render(write_still=True)
print(f"rendered {out}")
