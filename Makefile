# Convenience targets; each one goes through ./dev, which installs what is missing first.
.PHONY: run test figures figures-quick bench split-study accuracy stress local-eps

run:            ## solve the W = 19, theta = 28 deg paper case
	./dev run
test:           ## the test suite (what CI runs)
	./dev test
figures:        ## regenerate every paper figure into docs/figures/ (about 3 min)
	./dev figures
figures-quick:  ## coarser grids, a few minutes
	./dev figures --quick
bench:          ## solver presets x grids x ranks (runs/bench/results/)
	./dev study bench
split-study:    ## which field split works (runs/bench/results/split_study.*)
	./dev study split_study
accuracy:       ## error against cost (runs/accuracy/results/)
	./dev study accuracy
stress:         ## the robustness matrix (runs/stress/results/)
	./dev study matrix
local-eps:      ## the local rheology's eps study (runs/validation/results/local_eps.*, docs/figures/local_eps.png)
	./dev study local_eps
