version: 1
material: {type: principled, base_color: [0.91, 0.92, 0.92], metallic: 1.0, roughness: 0.35,
           specular_ior_level: 0.5, anisotropic: 0.2, anisotropic_rotation: 0.25}
