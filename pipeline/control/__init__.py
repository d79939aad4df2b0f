"""Control: the zone environment inside the learned PI-ModNN ensemble, the reward, SAC with hybrid
replay, and the closed-loop evaluation on the virtual site (the only module here that imports it)."""
