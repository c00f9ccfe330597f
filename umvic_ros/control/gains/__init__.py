"""UMVIC gains: ``gainset`` (GainSet), ``schedule`` (GainSchedule, the gains section) and ``validation``."""
