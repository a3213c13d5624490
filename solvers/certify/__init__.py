"""What makes a plan `optimal`: the continuous-time clearance bound (:mod:`.clearance`), the
controls re-simulated by an independent integrator (:mod:`.verify`), the actuator limits proven
on the control interpolant (:mod:`.limits`), the energy figures (:mod:`.energy`) and the swept
keep-outs of fast obstacles for the next mesh (:mod:`.swept`)."""
