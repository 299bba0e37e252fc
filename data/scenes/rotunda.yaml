# A round house as triangle meshes (data/meshes/, made by scripts/make_rotunda.py): an outer
# ring wall 8.2 m across; a round hall in the middle with a pillar and three doorways; three
# radial walls parting the ring round the hall into three rooms; a round table in one of them.
name: rotunda
wall_height: 1.2
meshes:
  - file: ../meshes/rotunda.obj
  - {file: ../meshes/rotunda_table.obj, material: furniture}
victims:
  - {position: [1.01, 3.86], yaw: 4.79}
  - {position: [5.85, 1.54], yaw: 0.60}
access_point: [4.1, 5.6]
robots:
  - [4.65, 5.05, 2.62]
  - [4.10, 5.20, 3.14]
  - [3.55, 5.05, 3.67]
