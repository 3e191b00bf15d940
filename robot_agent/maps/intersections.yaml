# A small town: four 3-way and one 4-way intersection joined by straights and curves.
# Same format as loop.yaml.
tile_size: 0.585
tiles:
  - [floor, floor, floor, floor, floor, floor, floor]
  - [floor, curve_left/W, straight/W, 3way_left/W, straight/W, curve_left/N, floor]
  - [floor, straight/S, grass, straight/S, grass, straight/N, floor]
  - [floor, 3way_left/S, straight/E, 4way, straight/E, 3way_left/N, floor]
  - [floor, straight/S, grass, straight/N, grass, straight/N, floor]
  - [floor, curve_left/S, straight/E, 3way_left/E, straight/E, curve_left/E, floor]
  - [floor, floor, floor, floor, floor, floor, floor]
start: {tile: [2, 5], heading_deg: 0}
