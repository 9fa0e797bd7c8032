"""Design: the systems of plant (1) (built in, from a file, or the rig's linearisation), the LMI
synthesis with its independently verified certificate, and the gains it gives."""
