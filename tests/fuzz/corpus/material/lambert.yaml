version: 1
material: {type: lambert, albedo: [0.5, 0.5, 0.5]}
