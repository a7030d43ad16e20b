"""sitl_plant: the paper's point-mass Aerosonde (eqs. 1-11) as a software-in-the-loop plant."""
