# Animation (section 6): `make bench` also writes the animation table, bench/out/animation.md.
.PHONY: bench-animation

## make bench-animation: time per frame and flicker, key frames vs every frame (long: it
## optimises 120 frames of 640x360 one by one for the per-frame rows).
bench-animation: venv
	$(PYTHON) bench/bench_animation.py

bench: bench-animation
