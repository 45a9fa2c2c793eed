# A sample site map in Nav2 map_server format (docs/field.md): the intruder world's 8x8 map with
# 2 m cells, its lower-left corner at (10, -5) in the map frame. `ros2 run nav2_map_server
# map_server --ros-args -p yaml_filename:=field_site.yaml` serves the same map.
image: field_site.pgm
mode: trinary
resolution: 2.0
origin: [10.0, -5.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.25
