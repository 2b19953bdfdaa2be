"""System identification of the flexible-joint arm: the excitation (signals and the control step that plays them
on the bus) and the fit of :mod:`flexrt.model.plant`'s parameters to the recorded encoders."""
