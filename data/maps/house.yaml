# The default house (data/scenes/house.yaml, without its victims) as three robots mapped it:
# `mustaksheef mission --scene HOUSE_WITHOUT_VICTIMS --robots 3 --fidelity full --explore-all`
# (KISS-ICP poses, seed 0, 2026-12-24), its map.pgm cut to the known cells and 4 more.
image: house.pgm
mode: trinary
resolution: 0.05
origin: [-0.55, -0.4, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
