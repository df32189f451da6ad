# Carving the demo's relief on a 3-axis router with a 3.175 mm (1/8 inch) ball-nose: what the
# ball cannot reach (carve: the material it leaves, in mm) and the G-code that cuts it
# (toolpath: a finishing raster along x), docs/carving.md. The relief is built as
# graphs/demo.yaml builds it, smaller. Machine zero: X0 Y0 at the stock's lower-left corner, Z0
# at its top; the stock is 80 mm wide and base_mm + depth_mm = 7 mm thick. `reach` and `path`
# place the relief alike: change width_mm, depth_mm, base_mm or the tool in both
# (--set reach.tool_mm=2 --set path.tool_mm=2). rough.nc is the roughing program, run first:
# one that moves nothing until a flat end mill is given,
#
#   relief run graphs/carve.yaml --set path.rough_tool_mm=6 --set path.stepdown_mm=1.5
#
# Tune the relief for the ball until reach.csv's area_left_pct drops, e.g.
# --set split.sigma_c=20 (softer feet where the objects meet the ground).
version: 1
name: carve
description: the demo's relief carved with a 3.175 mm ball, what it leaves and the G-code
nodes:
  scene:
    type: sample
    params: {name: scene, size: 320}
  split:
    type: bilateral_split
    in: {normals: scene.normals}
    params: {sigma_c: 6.0, sigma_s: 0.9}
  body:
    type: edit_region
    in: {normals: split.base, mask: scene.mask}
    params: {op: smooth, sigma: 12.0, strength: 1.0}
  boost:
    type: tune_detail
    in: {detail: split.detail}
    params: {beta: 1.2, gamma: 0.6}
  merged:
    type: compose
    in: {detail: boost, base: body}
  grad:
    type: gradient
    in: {normals: merged}
    params: {alpha: 1.0}
  relief:
    type: solve
    in: {gradient: grad, mask: scene.mask}
    params: {lambda: 0.05, boundary: zero}
  reach:
    type: carve
    in: {height: relief, mask: scene.mask}
    params: {width_mm: 80, depth_mm: 5, base_mm: 2, tool: ball, tool_mm: 3.175}
  path:
    type: toolpath
    in: {height: relief, mask: scene.mask}
    params: {width_mm: 80, depth_mm: 5, base_mm: 2, tool: ball, tool_mm: 3.175,
             stepover_mm: 0.8, direction: x, feed_mm_min: 1500, plunge_mm_min: 400,
             rpm: 18000, safe_mm: 5}
  look:
    type: shade
    in: {height: relief}
  left_look:
    type: shade
    in: {height: reach.left}
    params: {exaggeration: 40}
  c_look: {type: caption, in: {image: look}, params: {text: "the relief"}}
  c_left: {type: caption, in: {image: left_look}, params: {text: "left by a ${reach.tool_mm} mm ${reach.tool}"}}
  c_path: {type: caption, in: {image: path.preview}, params: {text: "finishing, stepover ${path.stepover_mm} mm"}}
  sheet:
    type: tile_images
    in: {a: c_look, b: c_left, c: c_path}
    params: {columns: 3}
outputs:
  relief.nc: path.gcode
  rough.nc: path.rough
  left.tif: reach.left
  preview.png: path.preview
  sheet.png: sheet
  reach.csv: reach.table
  toolpath.csv: path.table
