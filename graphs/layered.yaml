# Layered stylization, Fig. grape and Fig. flower of the paper: a step function h(u, v) with one
# level per layer pulls the relief onto separate depth layers. The layers come from the sample
# scene itself: its height is split by thresholds (node quantize) into the base plate, the low
# parts and the tall parts; h_function kind steps gives each label its level.
#
#   relief run graphs/layered.yaml --out out/layered
version: 1
name: layered
description: Fig. grape / flower, three depth layers from a step function over labels
nodes:
  src:
    type: sample
    params: {name: scene, size: 384}
  layers:
    type: quantize
    in: {height: src.height, mask: src.mask}
    params: {thresholds: [4.0, 30.0]}
  steps:
    type: h_function
    in: {labels: layers, mask: src.mask}
    params: {kind: steps, levels: [0.0, 12.0, 24.0], blur: 1.5}
  grad:
    type: gradient
    in: {normals: src.normals}
    params: {alpha: 2.0}
  plain:
    type: solve
    in: {gradient: grad, mask: src.mask}
    params: {lambda: 0.0}
  layered:
    type: solve
    in: {gradient: grad, h: steps, mask: src.mask}
    params: {lambda: 0.3}
  look_plain:   {type: shade, in: {height: plain}}
  look_layered: {type: shade, in: {height: layered}}
outputs:
  labels.png: layers
  h_steps.exr: steps
  b_constant_h.png: look_plain
  d_layered.png: look_layered
  d_layered.exr: layered
