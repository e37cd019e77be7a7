"""The judge service: select the stage (and skill) to repair, verify a repair, check completion."""
