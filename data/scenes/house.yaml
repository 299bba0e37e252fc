# The default apartment, after the paper's simulated house (Figs. 9-10): about 12 m x 9 m,
# a corridor across the middle, a living room, kitchen and bathroom below it, two bedrooms and
# an office above it, furniture in every room, two victims, the radio access point by the
# entrance and three JetBots starting side by side at the corridor's west end.
# Units: metres and radians, z up, origin at the south-west corner.
name: house
wall_height: 1.2
wall_thickness: 0.1
walls:
  # outline
  - [0, 0, 12, 0]
  - [12, 0, 12, 9]
  - [12, 9, 0, 9]
  - [0, 9, 0, 0]
  # corridor, south side (doors: living 2.0-3.0, kitchen 6.8-7.8, bathroom 10.0-11.0)
  - [0, 4, 2, 4]
  - [3, 4, 6.8, 4]
  - [7.8, 4, 10, 4]
  - [11.0, 4, 12, 4]
  # corridor, north side (doors: bedroom 1 1.5-2.5, bedroom 2 5.5-6.5, office 9.5-10.5)
  - [0, 5.4, 1.5, 5.4]
  - [2.5, 5.4, 5.5, 5.4]
  - [6.5, 5.4, 9.5, 5.4]
  - [10.5, 5.4, 12, 5.4]
  # living room | kitchen (door 1.0-2.0), kitchen | bathroom
  - [5.5, 0, 5.5, 1.0]
  - [5.5, 2.0, 5.5, 4]
  - [9, 0, 9, 4]
  # bedroom 1 | bedroom 2 | office
  - [4, 5.4, 4, 9]
  - [8, 5.4, 8, 9]
furniture:
  # living room: sofa, coffee table, cabinet
  - {center: [2.0, 0.45], size: [2.0, 0.8, 0.8]}
  - {center: [4.0, 2.5], size: [1.2, 0.8, 0.75]}
  - {center: [0.3, 3.0], size: [0.45, 1.0, 1.0]}
  # kitchen: counter, table
  - {center: [7.25, 0.35], size: [2.5, 0.6, 0.9]}
  - {center: [7.0, 2.5], size: [1.0, 0.8, 0.75]}
  # bathroom: tub, sink cabinet
  - {center: [11.55, 0.9], size: [0.8, 1.7, 0.6]}
  - {center: [9.35, 3.0], size: [0.6, 0.5, 0.85]}
  # bedroom 1: bed, wardrobe
  - {center: [2.0, 7.95], size: [1.4, 2.0, 0.5]}
  - {center: [0.35, 6.05], size: [0.6, 1.2, 1.2]}
  # bedroom 2: bed, desk
  - {center: [7.25, 7.95], size: [1.4, 2.0, 0.5]}
  - {center: [4.35, 8.35], size: [0.6, 1.2, 0.75]}
  # office: desk, cabinet, shelf
  - {center: [10.0, 8.6], size: [1.4, 0.7, 0.75]}
  - {center: [8.3, 5.9], size: [0.5, 0.9, 1.0]}
  - {center: [11.75, 6.6], size: [0.4, 1.2, 1.2]}
victims:
  - {position: [1.8, 2.2], yaw: 0.0}
  - {position: [10.3, 6.6], yaw: 0.1}
access_point: [1.0, 5.2]
robots:
  - [0.6, 4.7, 0.0]
  - [1.1, 4.7, 0.0]
  - [1.6, 4.7, 0.0]
