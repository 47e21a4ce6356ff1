"""Other rigs: the law a gkeiel recording ran (gkeiel), the synthetic rig of issue 18 (synthetic)."""
