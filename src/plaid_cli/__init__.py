"""plaid: progressive multi-skill RL of locomotion (PLAID, Berseth et al., ICLR 2018)."""

__version__ = "0.2.0"
