// diffusion: placeholder (issue 5, being written).
