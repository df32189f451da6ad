# Detail boost and soften, after the paper's Fig. dragon (section 7) and equation (rescale),
# R(theta) = beta * theta_m * (theta / theta_m)^gamma applied to the detail layer:
#   as_is:   the relief of the detail image itself (Fig. dragon a);
#   boosted: beta 1, gamma 1/2 (Fig. dragon b): small details are enhanced;
#   softened: beta 1/2, gamma 2 (Fig. dragon c): details are attenuated.
# Each detail image is integrated on its own, like the figure's reliefs made from a detail image.
# The same settings are the presets boost-details and soften-details.
#
#   relief run graphs/detail_tuning.yaml
# Try: --set split.sigma_c=8 (a wider band), --set boosted.gamma=0.3.
version: 1
name: detail-tuning
description: the detail layer as it is, boosted (beta 1, gamma 1/2) and softened (beta 1/2, gamma 2)
nodes:
  golf:
    type: sample
    params: {name: golf, size: 512}
  split:
    type: bilateral_split
    in: {normals: golf.normals}
    params: {sigma_c: 4.0, sigma_s: 0.9}
  boosted:
    type: tune_detail
    in: {detail: split.detail}
    params: {beta: 1.0, gamma: 0.5}
  softened:
    type: tune_detail
    in: {detail: split.detail}
    params: {beta: 0.5, gamma: 2.0}
  grad_a:
    type: gradient
    in: {normals: split.detail}
  relief_a:
    type: solve
    in: {gradient: grad_a, mask: golf.mask}
    params: {lambda: 0.05, boundary: zero}
  solid_a:
    type: mesh
    in: {height: relief_a}
    params: {width_mm: 80, depth_mm: 3, base_mm: 2}
  look_a:
    type: shade
    in: {height: relief_a}
  grad_b:
    type: gradient
    in: {normals: boosted}
  relief_b:
    type: solve
    in: {gradient: grad_b, mask: golf.mask}
    params: {lambda: 0.05, boundary: zero}
  solid_b:
    type: mesh
    in: {height: relief_b}
    params: {width_mm: 80, depth_mm: 3, base_mm: 2}
  look_b:
    type: shade
    in: {height: relief_b}
  grad_c:
    type: gradient
    in: {normals: softened}
  relief_c:
    type: solve
    in: {gradient: grad_c, mask: golf.mask}
    params: {lambda: 0.05, boundary: zero}
  solid_c:
    type: mesh
    in: {height: relief_c}
    params: {width_mm: 80, depth_mm: 3, base_mm: 2}
  look_c:
    type: shade
    in: {height: relief_c}
outputs:
  as_is.stl: solid_a
  as_is.png: look_a
  boosted.stl: solid_b
  boosted.png: look_b
  softened.stl: solid_c
  softened.png: look_c
  detail.png: split.detail
  detail_boosted.png: boosted
  detail_softened.png: softened
