# Band mixing, after the paper's Fig. examples k and l (section 7: "combining various normal
# images which are extracted through different bands using our decomposition filter"). Two
# decompositions of the same normals, at sigma_c 2 and 12, give three layers:
#   fine   = N (-) B2              (the detail of the small band),
#   middle = B2 (-) B12            (subtract: what lies between the two bands),
#   coarse = B12                   (the large-scale shape).
# The coarse shape is mostly flattened toward the plane, the middle band is boosted and the fine
# band softened, then the layers are stacked again with compose: (fine (+) (middle (+) coarse)).
#
#   relief run graphs/band_mixing.yaml
# Try: --set mid_boost.beta=2.0, --set coarse_flat.strength=0.3, --set fine.sigma_c=1.
version: 1
name: band-mixing
description: two sigma_c bands combined with subtract and compose (Fig. examples k-l)
nodes:
  scene:
    type: sample
    params: {name: scene, size: 512}
  fine:
    type: bilateral_split
    in: {normals: scene.normals}
    params: {sigma_c: 2.0, sigma_s: 0.9}
  coarse:
    type: bilateral_split
    in: {normals: scene.normals}
    params: {sigma_c: 12.0, sigma_s: 0.9}
  middle:
    # the band between the two scales: B2 (-) B12
    type: subtract
    in: {a: fine.base, b: coarse.base}
  mid_boost:
    type: tune_detail
    in: {detail: middle}
    params: {beta: 1.5, gamma: 0.8}
  fine_soft:
    type: tune_detail
    in: {detail: fine.detail}
    params: {beta: 0.7, gamma: 1.0}
  coarse_flat:
    # no mask connected and no region: the whole image is turned toward (0, 0, 1)
    type: edit_region
    in: {normals: coarse.base}
    params: {op: flatten, strength: 0.6, blend: 0.0}
  layered:
    type: compose
    in: {detail: mid_boost, base: coarse_flat}
  merged:
    type: compose
    in: {detail: fine_soft, base: layered}
  grad:
    type: gradient
    in: {normals: merged}
    params: {alpha: 1.0}
  relief:
    type: solve
    in: {gradient: grad, mask: scene.mask}
    params: {lambda: 0.05, boundary: zero}
  solid:
    type: mesh
    in: {height: relief}
    params: {width_mm: 120, depth_mm: 5, base_mm: 2}
  look:
    type: shade
    in: {height: relief}
outputs:
  band_mixing.stl: solid
  preview.png: look
  height.exr: relief
  normals.png: merged
  band_fine.png: fine.detail
  band_middle.png: middle
  band_coarse.png: coarse.base
