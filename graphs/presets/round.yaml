description: round, full volume - the normals integrated as they are (alpha 0), no pull toward the plane
params:
  gradient: {alpha: 0.0}
  solve: {lambda: 0.0}
recipes: [demo, standard, from_model, hybrid, from_image]
