version: 1
material: {type: measured, table: brdf.csv, tint: [1, 1, 1]}
