"""Robustifying pre-filter design (section 2 of the paper): ``design.design("scara" | "crane")``.

``grid`` (vertices), ``linearize`` (set-point linearisation), ``cover`` (W1, W2 as ucover
does), ``weights`` (M, We, Wu and the printed W1, W2), ``synthesis`` (augmented plant,
H-infinity per channel), ``mu`` (robust stability and performance by the structured singular
value), ``design`` (the pipeline and its checks).
"""
