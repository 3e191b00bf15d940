# A 4 x 3 loop: the smallest track with straights and curves in every direction.
# gd1 format: rows top to bottom, "kind/ORIENT"; the orientation turns the tile
# counter-clockwise: E = 0, N = 90, W = 180, S = 270 degrees, as in the published Duckietown
# maps (loop_empty's top-left corner is curve_left/W). tile_size in metres. "starts" is ours:
# the start poses of a lab's robots in order (the first is a single robot's), each a tile
# [column, row] and a heading in degrees (0 = east), in the centre of the right lane; here
# one on each of three sides, all going counter-clockwise.
tile_size: 0.585
tiles:
  - [floor, floor, floor, floor, floor, floor]
  - [floor, curve_left/W, straight/W, straight/W, curve_left/N, floor]
  - [floor, straight/S, grass, grass, straight/N, floor]
  - [floor, curve_left/S, straight/E, straight/E, curve_left/E, floor]
  - [floor, floor, floor, floor, floor, floor]
starts:
  - {tile: [2, 3], heading_deg: 0}
  - {tile: [3, 1], heading_deg: 180}
  - {tile: [1, 2], heading_deg: 270}
