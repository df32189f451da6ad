description: soften details - R(theta) with beta 1/2, gamma 2 (Fig. dragon c)
params:
  tune_detail: {beta: 0.5, gamma: 2.0}
recipes: [demo, detail_tuning, from_model]
