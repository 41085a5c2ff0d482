maze: {name: umaze, horizon: 128}
