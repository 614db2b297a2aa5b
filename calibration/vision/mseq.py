"""Primitive polynomials over GF(2) and the maximum-length sequences (m-sequences) they generate.

A polynomial over GF(2) is held as a Python ``int`` whose bit ``i`` is the coefficient of
``x^i``: ``x^9 + x^4 + 1`` is ``0b1000010001 == 529``. Nothing here trusts a table: a
polynomial is accepted as primitive only after :func:`is_primitive` has checked it::

    p = poly_from_exponents([9, 4, 0])
    assert is_irreducible(p) and is_primitive(p)
    seq = m_sequence(p)          # (511,) uint8, every non-zero 9-bit word exactly once per period

The shift register is the Fibonacci form of ``p(x) = x^n + c_{n-1} x^{n-1} + ... + c_0``:
``s[k + n] = sum_i c_i * s[k + i] (mod 2)``. It has period ``2^n - 1`` exactly when ``p`` is
primitive (the order of ``x`` modulo ``p`` is ``2^n - 1``).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def poly_from_exponents(exponents: Iterable[int]) -> int:
    """``[9, 4, 0]`` -> the int of ``x^9 + x^4 + 1``; a repeated exponent cancels (mod 2)."""
    p = 0
    for e in exponents:
        if isinstance(e, bool) or not isinstance(e, int) or e < 0:
            raise ValueError(f"exponent {e!r} is not a non-negative integer")
        p ^= 1 << e
    return p


def poly_exponents(p: int) -> list[int]:
    """The exponents of the non-zero terms of ``p``, highest first (``529`` -> ``[9, 4, 0]``)."""
    return [i for i in range(p.bit_length() - 1, -1, -1) if (p >> i) & 1]


def poly_str(p: int) -> str:
    """Human form, ``x^9 + x^4 + 1``."""
    terms = {0: "1", 1: "x"}
    return " + ".join(terms.get(e, f"x^{e}") for e in poly_exponents(p)) or "0"


def degree(p: int) -> int:
    return p.bit_length() - 1


def _mulmod(a: int, b: int, p: int) -> int:
    """(a * b) mod p in GF(2)[x]."""
    n = degree(p)
    result = 0
    while b:
        if b & 1:
            result ^= a
        b >>= 1
        a <<= 1
        if (a >> n) & 1:
            a ^= p
    return result


def _powmod(a: int, e: int, p: int) -> int:
    """a^e mod p in GF(2)[x], by square and multiply."""
    result = 1
    a = _mod(a, p)
    while e:
        if e & 1:
            result = _mulmod(result, a, p)
        a = _mulmod(a, a, p)
        e >>= 1
    return result


def _mod(a: int, p: int) -> int:
    n = degree(p)
    while a and degree(a) >= n:
        a ^= p << (degree(a) - n)
    return a


def _gcd(a: int, b: int) -> int:
    while b:
        a, b = b, _mod(a, b)
    return a


def prime_factors(k: int) -> list[int]:
    """Distinct prime factors of ``k >= 1`` by trial division (fine for k < 2^40)."""
    factors, d = [], 2
    while d * d <= k:
        if k % d == 0:
            factors.append(d)
            while k % d == 0:
                k //= d
        d += 1 if d == 2 else 2
    if k > 1:
        factors.append(k)
    return factors


def is_irreducible(p: int) -> bool:
    """Rabin's test: p of degree n is irreducible iff x^(2^n) = x mod p and, for every prime
    q | n, gcd(x^(2^(n/q)) - x, p) = 1."""
    n = degree(p)
    if n < 1:
        return False
    if n == 1:
        return True
    x = 0b10
    if _powmod(x, 1 << n, p) != _mod(x, p):
        return False
    for q in prime_factors(n):
        if _gcd(_powmod(x, 1 << (n // q), p) ^ x, p) != 1:
            return False
    return True


def is_primitive(p: int) -> bool:
    """True iff ``p`` is irreducible and x has order exactly 2^n - 1 modulo p.

    Order check: x^(2^n - 1) = 1 and x^((2^n - 1)/q) != 1 for every prime q | 2^n - 1.
    """
    n = degree(p)
    if n < 1 or not (p & 1) or not is_irreducible(p):
        return False
    period = (1 << n) - 1
    if _powmod(0b10, period, p) != 1:
        return False
    return all(_powmod(0b10, period // q, p) != 1 for q in prime_factors(period))


def find_primitive(n: int) -> int:
    """The primitive polynomial of degree ``n`` with the fewest terms, smallest int among those.

    Found by search and verified with :func:`is_primitive`, not looked up.
    """
    if n < 1:
        raise ValueError(f"degree {n} < 1")
    candidates = sorted(range((1 << n) | 1, 1 << (n + 1), 2), key=lambda p: (bin(p).count("1"), p))
    for p in candidates:
        if is_primitive(p):
            return p
    raise ValueError(f"no primitive polynomial of degree {n}")  # impossible for n >= 1


def m_sequence(p: int, length: int | None = None) -> np.ndarray:
    """The LFSR sequence of ``p`` from the initial state s_0..s_{n-1} = 1, 0, ..., 0.

    Args:
        p: a polynomial int of degree n (primitive for a maximum-length sequence).
        length: number of bits to return; default one period, 2^n - 1.
    Returns:
        (length,) uint8 array of 0/1.
    """
    n = degree(p)
    if n < 1:
        raise ValueError("polynomial degree < 1")
    if length is None:
        length = (1 << n) - 1
    taps = [i for i in range(n) if (p >> i) & 1]
    out = np.zeros(max(length, n), dtype=np.uint8)
    out[0] = 1
    for k in range(n, length):
        bit = 0
        for i in taps:
            bit ^= out[k - n + i]
        out[k] = bit
    return out[:length]
