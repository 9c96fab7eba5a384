"""One control tick: motion estimation, compensation, admittance, safety caps, inversion."""
