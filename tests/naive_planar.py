"""A slow, obvious decoder of the planar band coding (bmsdb/store/planar.py), in
plain Python: each cell is the matrix's planar prediction from its three decoded
neighbours plus its residual, modulo 2**16."""
from __future__ import annotations

NO_PAIR = 65535


def unzigzag(z: int) -> int:
    return (z >> 1) if z % 2 == 0 else -((z + 1) >> 1)


def decode_band(residuals, far_from=None, far_factor=1):
    """residuals: list of lists (M rows of W ints) -> list of lists of codes."""
    m = len(residuals)
    w = len(residuals[0]) if m else 0
    x = {}                                   # matrix cell (i, j) -> value, j = i + k

    def at(i, j):
        # a neighbour outside the band (a row or column before the first, the
        # lower triangle, or past the band's last lag) predicts nothing: 0
        if i < 0 or j < i or j - i >= w:
            return 0
        return x[i, j]

    out = [[NO_PAIR] * w for _ in range(m)]
    for i in range(m):
        for k in range(w):
            j = i + k
            if j >= m:
                continue
            # b[i,k] - b[i,k-1] - (b[i-1,k+1] - b[i-1,k]) = r, in matrix cells:
            left = at(i, j - 1) if k > 0 else 0
            up, upleft = at(i - 1, j), at(i - 1, j - 1)
            if k + 1 >= w:         # b[i-1, k+1] lies past the band: its d counts as 0
                up = upleft = 0
            x[i, j] = (left + up - upleft + unzigzag(residuals[i][k])) % 65536
            out[i][k] = x[i, j]
    if far_factor != 1:
        for i in range(m):
            for k in range(far_from, w):
                if out[i][k] != NO_PAIR:
                    out[i][k] = out[i][k] * far_factor % 65536
    return out
