description: layered - a strong pull toward the auxiliary h function (steps give distinct depth levels)
params:
  gradient: {alpha: 1.5}
  solve: {lambda: 0.6}
recipes: [layered]
