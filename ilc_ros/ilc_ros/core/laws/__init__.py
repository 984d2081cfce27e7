"""Learning laws and their design: eq. 8, the Q-filtered and model laws, the reference update,
filters, and the design check that proves a law convergent before it runs."""
