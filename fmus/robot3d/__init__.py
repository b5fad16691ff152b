"""3-D flexible multibody chain in quasi-coordinates with Timoshenko bars (paper 3)."""
