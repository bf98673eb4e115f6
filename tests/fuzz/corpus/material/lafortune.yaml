version: 1
material: {type: lafortune, kd: [0.1, 0.1, 0.1],
           lobes: [{cx: -1, cy: -1, cz: 1, n: 40, rho: [0.5, 0.45, 0.4]}]}
