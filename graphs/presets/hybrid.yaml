description: hybrid - flattened bodies with prominent details (the base layer smoothed, the detail boosted)
params:
  edit_region: {op: smooth, sigma: 16.0, strength: 1.0}
  tune_detail: {beta: 1.3, gamma: 0.6}
  gradient: {alpha: 1.5}
  solve: {lambda: 0.1}
recipes: [demo, hybrid]
