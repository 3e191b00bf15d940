# A 12 x 3 loop for a fleet of twenty robots: 22 straight tiles, a robot on each (the lab
# puts robots beyond the declared starts in the right lane of further straight tiles).
tile_size: 0.585
tiles:
  - [floor, floor, floor, floor, floor, floor, floor, floor, floor, floor, floor, floor, floor, floor]
  - [floor, curve_left/W, straight/W, straight/W, straight/W, straight/W, straight/W, straight/W, straight/W, straight/W, straight/W, straight/W, curve_left/N, floor]
  - [floor, straight/S, grass, grass, grass, grass, grass, grass, grass, grass, grass, grass, straight/N, floor]
  - [floor, curve_left/S, straight/E, straight/E, straight/E, straight/E, straight/E, straight/E, straight/E, straight/E, straight/E, straight/E, curve_left/E, floor]
  - [floor, floor, floor, floor, floor, floor, floor, floor, floor, floor, floor, floor, floor, floor]
