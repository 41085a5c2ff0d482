maze: {name: large, horizon: 384}
