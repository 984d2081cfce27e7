"""Feedback and its guards: PD and ID controllers, the mixer, joint limits and safety rules."""
