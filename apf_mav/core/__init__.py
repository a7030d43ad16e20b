"""The guidance core and the models it needs: airframe, gains, frames, fields, command law, mission,
guidance, estimator, feasibility. Pure: no I/O, no MAVLink."""
