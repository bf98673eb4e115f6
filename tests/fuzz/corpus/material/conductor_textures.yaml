version: 1
material:
  type: conductor
  metal: copper
  roughness: 0.4
  textures: {base_color: albedo.png, roughness: roughness.png, normal: normal.png,
             normal_convention: directx, mapping: triplanar, scale_mm: 10, triplanar_sharpness: 4}
