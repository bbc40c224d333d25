"""End-to-end runs that wire the layers together: plan -> simulate (fleet + control center) -> reconstruct ->
evaluate -> report. The only place where the simulator (which owns ground truth) and the control center
(which must never see it) meet; truth flows from the simulator straight into the evaluation files."""
