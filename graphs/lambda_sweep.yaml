# Fig. budda2 of the paper: the same normal image integrated with a constant auxiliary function
# h(u, v) = 0 and lambda = 0, 0.1, 0.5 and 1 (equation variational). A larger lambda biases the
# relief toward h: the height range shrinks and the result looks flatter.
#
#   relief run graphs/lambda_sweep.yaml --out out/lambda_sweep
version: 1
name: lambda_sweep
description: Fig. budda2, bas-reliefs of one normal image for lambda 0, 0.1, 0.5 and 1 (constant h)
nodes:
  src:
    type: sample
    params: {name: scene, size: 384}
  grad:
    type: gradient
    in: {normals: src.normals}
    params: {alpha: 1.0}
  flat:
    type: h_function
    in: {like: src.normals}
    params: {kind: constant, value: 0.0}
  lam_0:
    type: solve
    in: {gradient: grad, h: flat, mask: src.mask}
    params: {lambda: 0.0}
  lam_0_1:
    type: solve
    in: {gradient: grad, h: flat, mask: src.mask}
    params: {lambda: 0.1}
  lam_0_5:
    type: solve
    in: {gradient: grad, h: flat, mask: src.mask}
    params: {lambda: 0.5}
  lam_1:
    type: solve
    in: {gradient: grad, h: flat, mask: src.mask}
    params: {lambda: 1.0}
  look_0:   {type: shade, in: {height: lam_0}}
  look_0_1: {type: shade, in: {height: lam_0_1}}
  look_0_5: {type: shade, in: {height: lam_0_5}}
  look_1:   {type: shade, in: {height: lam_1}}
outputs:
  a_lambda_0.exr: lam_0
  b_lambda_0.1.exr: lam_0_1
  c_lambda_0.5.exr: lam_0_5
  d_lambda_1.exr: lam_1
  a_lambda_0.png: look_0
  b_lambda_0.1.png: look_0_1
  c_lambda_0.5.png: look_0_5
  d_lambda_1.png: look_1
