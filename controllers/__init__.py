"""Linearising feedback, tracking laws, references and the monolithic closed loop (plain numpy).

``scara``: computed-torque feedback + eq 5; ``crane``: dynamic flatness-based feedback, eqs 26-33;
``reference``: step / model-filtered step / sinusoid trajectories with derivatives;
``closed_loop``: plant at p, feedback at p0 and an optional pre-filter as one ODE.
"""
