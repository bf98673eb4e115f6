version: 1
material: {type: ward, kd: [0.2, 0.2, 0.2], ks: [0.3, 0.3, 0.3], alpha_x: 0.1, alpha_y: 0.2}
