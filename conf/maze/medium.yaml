maze: {name: medium, horizon: 256}
