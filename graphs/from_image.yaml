# Bas-relief from a single photograph (the paper's section 5, Fig. hulu): the photograph gives
# the fine detail, a few of its edges give the base shape.
#
#   photo -> image_to_normals -> bilateral_split (detail) --+
#   photo -> sketch -> sketch_to_base (base) ---------------+-> compose -> gradient -> solve
#                                                                 -> mesh (STL) and shade (preview)
#
# Your own photograph: the source is an ordinary image file, so point it elsewhere with
#   relief run graphs/from_image.yaml --set src.path=photo.jpg
# (a --set path is relative to the folder you run from). Then tune, e.g.:
#   --set strokes.min_length=80       keep fewer, longer strokes (the sketch is in sketch.png)
#   --set strokes.low=20 --set strokes.high=60    more edges on a low-contrast photograph
#   --set base.iterations=1000        plumper base (100 = flattened, Fig. pigbase)
#   --set base.z=0.3                  lift the base more
#   --set normals.gain=0.5            gentler photo detail (alpha2 sets the steepest tilt)
# The default picture, data/gourd.png, is the procedural `sample_image` gourd written by
# data/make_samples.py (a file rather than the sample_image node, so that the same node takes
# your photograph).
version: 1
name: from-image
description: two-scale bas-relief from one photograph (detail from the image, base from strokes)
nodes:
  src:
    type: load_image
    params: {path: data/gourd.png}
  normals:
    type: image_to_normals
    in: {image: src}
    params: {alpha1: 1.0, alpha2: 1.6, ksize: 3, gain: 1.0}
  split:
    type: bilateral_split
    in: {normals: normals}
    params: {sigma_c: 3.0, sigma_s: 0.9}
  strokes:
    type: sketch
    in: {image: src}
    params: {low: 30, high: 90, blur: 2.0, min_length: 40}
  base:
    type: sketch_to_base
    in: {sketch: strokes}
    params: {iterations: 500, omega: 1.0, z: 0.5, edge_blur: 2.0, work_size: 128}
  merged:
    type: compose
    in: {detail: split.detail, base: base}
  grad:
    type: gradient
    in: {normals: merged}
    params: {alpha: 1.0}
  relief:
    type: solve
    in: {gradient: grad}
    params: {lambda: 0.0, boundary: zero}
  solid:
    type: mesh
    in: {height: relief}
    params: {width_mm: 100, depth_mm: 5, base_mm: 2}
  look:
    type: shade
    in: {height: relief}
outputs:
  relief.stl: solid
  height.exr: relief
  preview.png: look
  sketch.png: strokes
  detail.png: split.detail
  base.png: base
  normals.png: merged
