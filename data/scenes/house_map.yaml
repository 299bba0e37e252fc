# The default house as its robots mapped it (data/maps/house.yaml, a nav2 map), made a scene
# again: every cell of the map that is not free is wall, as high as the walls (furniture
# included: a 2D map knows no heights). The victims, access point and start poses are the
# default house's (data/scenes/house.yaml).
# Units: metres and radians, z up, in the map's frame (here the default house's).
name: house_map
map: ../maps/house.yaml
wall_height: 1.2
victims:
  - {position: [1.8, 2.2], yaw: 0.0}
  - {position: [10.3, 6.6], yaw: 0.1}
access_point: [1.0, 5.2]
robots:
  - [0.6, 4.7, 0.0]
  - [1.1, 4.7, 0.0]
  - [1.6, 4.7, 0.0]
