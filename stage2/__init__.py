"""Stage 2 of the paper on simulated tasks: a frozen TacMamba encoder, a trainable soft-prompt
projector and a small stand-in VLA policy, trained by behaviour cloning with standard uniform or
Phase-Uniform Sampling, evaluated closed loop (``python -m stage2 bench``).

Above the host adapter: it uses ``vla_adapter``'s projector and demonstration features and ``sim_tasks``'
simulators; nothing below imports it."""
