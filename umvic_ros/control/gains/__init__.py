"""UMVIC gains: ``schedule`` (GainSet, GainSchedule, the gains section) and ``validation``."""
