"""steerguard.scenario"""
