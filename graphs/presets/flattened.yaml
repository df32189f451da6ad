description: flattened - steep parts compressed (alpha 2) and a pull toward the base plane (lambda 0.3); details stay
params:
  gradient: {alpha: 2.0}
  solve: {lambda: 0.3}
recipes: [demo, standard, from_model, hybrid, from_image, transfer]
