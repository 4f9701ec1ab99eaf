# Convenience wrappers; dev.py does the work and needs only python3.
.PHONY: demo test slow
demo:
	python3 dev.py demo
test:
	python3 dev.py test
slow:
	python3 dev.py slow
