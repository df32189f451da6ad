description: boost details - R(theta) with beta 1, gamma 1/2 (Fig. dragon b)
params:
  tune_detail: {beta: 1.0, gamma: 0.5}
recipes: [demo, detail_tuning, from_model]
