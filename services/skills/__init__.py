"""The skills server: the skill library behind the bus, one key per skill."""
