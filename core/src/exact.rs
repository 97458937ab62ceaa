//! Exact signs of the orientation and in-sphere (in-circle) determinants in fixed-width
//! integers, for the point sets the floating-point filters cannot decide.
//!
//! Why by hand, next to the `robust` crate: the lattice fills of PFEM scenes put eight points
//! on one sphere in every cube (four on one circle in every square), so most in-sphere tests
//! of a lattice are exact zeros, and `robust`'s adaptive predicates decide an exact zero only
//! after all of their stages (zeroing about 20 KB of stack arrays on the way in 3D). The 3D dam
//! break's first tessellation of its 5,888 lattice particles took 0.25 s, about 40 us a point
//! against 4 us a point for random ones; in 2D the in-circle tests were 61 % of the
//! tessellation of an exact lattice.
//!
//! A binary floating-point number is an integer times a power of two, so scaling the
//! coordinates of one test by the smallest power among them turns them into integers exactly;
//! when these fit in 62 bits (the points' coordinates span at most 62 binary orders, which any
//! cloud of particles a few thousand spacings across does unless a coordinate is a rounding
//! residue next to zero), the determinant is expanded exactly in 128- and 384-bit two's
//! complement arithmetic. Otherwise the functions return `None` and the caller runs the
//! adaptive predicate.

use nalgebra::{Vector2, Vector3};

/// A two's complement integer of `N` 64-bit limbs, least significant first: 256 bits hold the
/// 3x3 minors (below 2^192 in magnitude), 384 bits the in-sphere determinant (below 2^322).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Wide<const N: usize>([u64; N]);

impl<const N: usize> Wide<N> {
    const ZERO: Self = Wide([0; N]);

    /// The product of two magnitudes (at most `N` limbs between them), negated when `negative`.
    fn product(a: &[u64], b: &[u64], negative: bool) -> Self {
        debug_assert!(a.len() + b.len() <= N);
        let mut r = [0u64; N];
        for (i, &x) in a.iter().enumerate() {
            let mut carry = 0u128;
            for (j, &y) in b.iter().enumerate() {
                let t = x as u128 * y as u128 + r[i + j] as u128 + carry;
                r[i + j] = t as u64;
                carry = t >> 64;
            }
            r[i + b.len()] = carry as u64;
        }
        let w = Wide(r);
        if negative { w.negated() } else { w }
    }

    fn negated(self) -> Self {
        Self::ZERO.sub(self)
    }

    fn add(self, b: Self) -> Self {
        let mut r = [0u64; N];
        let mut carry = 0u128;
        for (o, (&x, &y)) in r.iter_mut().zip(self.0.iter().zip(&b.0)) {
            let t = x as u128 + y as u128 + carry;
            *o = t as u64;
            carry = t >> 64;
        }
        Wide(r)
    }

    fn sub(self, b: Self) -> Self {
        let mut r = [0u64; N];
        let mut borrow = false;
        for (o, (&x, &y)) in r.iter_mut().zip(self.0.iter().zip(&b.0)) {
            let (d1, b1) = x.overflowing_sub(y);
            let (d2, b2) = d1.overflowing_sub(borrow as u64);
            *o = d2;
            borrow = b1 || b2;
        }
        Wide(r)
    }

    fn is_negative(&self) -> bool {
        self.0[N - 1] >> 63 == 1
    }

    /// -1, 0 or 1 as a float.
    fn signum(&self) -> f64 {
        if self.is_negative() {
            -1.0
        } else if *self == Self::ZERO {
            0.0
        } else {
            1.0
        }
    }
}

impl Wide<5> {
    /// `l * m` for an unsigned and a signed 128-bit integer.
    fn mul_wide(l: u128, m: i128) -> Self {
        let u = m.unsigned_abs();
        Wide::product(&[l as u64, (l >> 64) as u64], &[u as u64, (u >> 64) as u64], m < 0)
    }
}

impl Wide<4> {
    /// `a * b` for a 64-bit and a 128-bit signed integer.
    fn mul_small(a: i64, b: i128) -> Self {
        let (m, n) = (a.unsigned_abs(), b.unsigned_abs());
        Wide::product(&[m], &[n as u64, (n >> 64) as u64], (a < 0) != (b < 0))
    }

    /// `self * b` for an unsigned 128-bit `b`, `self` below 2^192 in magnitude.
    fn mul_unsigned(self, b: u128) -> Wide<6> {
        let negative = self.is_negative();
        let m = if negative { self.negated() } else { self };
        debug_assert_eq!(m.0[3], 0, "magnitude below 2^192");
        Wide::product(&m.0[..3], &[b as u64, (b >> 64) as u64], negative)
    }
}

/// `v = m 2^e` with an integer `m` (`None` for zero; for a subnormal `|m| < 2^52`, and for a
/// value that is not finite `e > 971`).
fn binary_parts(v: f64) -> Option<(i64, i32)> {
    if v == 0.0 {
        return None;
    }
    let bits = v.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i32;
    let frac = (bits & ((1u64 << 52) - 1)) as i64;
    let (m, e) = if biased == 0 { (frac, -1074) } else { (frac | 1 << 52, biased - 1075) };
    Some((if v < 0.0 { -m } else { m }, e))
}

/// The coordinates as integers `n` with `x = n 2^E` for one `E`, each below 2^62 in magnitude,
/// or `None` when they span more binary orders than that (or one is subnormal or not finite).
fn scaled<const K: usize>(x: [f64; K]) -> Option<[i64; K]> {
    // The binary orders of each coordinate's lowest set bit and just above its highest one.
    let (mut lowest, mut above) = (i32::MAX, i32::MIN);
    for (m, e) in x.iter().filter_map(|&v| binary_parts(v)) {
        if m.unsigned_abs() < 1 << 52 || e > 971 {
            return None;
        }
        lowest = lowest.min(e + m.trailing_zeros() as i32);
        above = above.max(e + 53);
    }
    if lowest == i32::MAX {
        return Some([0; K]);
    }
    // 2^-lowest must be a normal number (all coordinates at 2^1023 would make it 0).
    if above - lowest > 62 || !(-1022..=1022).contains(&lowest) {
        return None;
    }
    // Scaling by a power of two is exact, and so is the conversion of the integer it gives.
    let scale = f64::from_bits(((1023 - lowest) as u64) << 52);
    Some(x.map(|v| (v * scale) as i64))
}

/// The points' coordinates in one array, point after point.
fn flat<const P: usize, const K: usize>(p: [&Vector3<f64>; P]) -> [f64; K] {
    debug_assert_eq!(K, 3 * P);
    let mut flat = [0.0; K];
    for (i, q) in p.iter().enumerate() {
        flat[3 * i..3 * i + 3].copy_from_slice(&[q.x, q.y, q.z]);
    }
    flat
}

/// The points' coordinates, scaled together (see [`scaled`]), as integer triples.
fn integer_points<const P: usize, const K: usize>(p: [&Vector3<f64>; P]) -> Option<[[i64; 3]; P]> {
    let n = scaled(flat::<P, K>(p))?;
    let mut out = [[0i64; 3]; P];
    for (i, o) in out.iter_mut().enumerate() {
        o.copy_from_slice(&n[3 * i..3 * i + 3]);
    }
    Some(out)
}

/// `p - q` componentwise (no overflow: both below 2^62 in magnitude).
fn minus(p: [i64; 3], q: [i64; 3]) -> [i64; 3] {
    [p[0] - q[0], p[1] - q[1], p[2] - q[2]]
}

/// `a b' - b a'` for 64-bit integers (below 2^127 in magnitude: no overflow).
fn cross2(a: i64, b2: i64, b: i64, a2: i64) -> i128 {
    a as i128 * b2 as i128 - b as i128 * a2 as i128
}

/// Sign of the orientation of the tetrahedron abcd (positive right-handed), exactly, as
/// [`crate::math::Dim::orient`] computes it in floating point.
pub fn orient3(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
    let [a, b, c, d] = integer_points::<4, 12>([a, b, c, d])?;
    let (u, v, w) = (minus(b, a), minus(c, a), minus(d, a));
    let det = Wide::mul_small(u[0], cross2(v[1], w[2], v[2], w[1]))
        .sub(Wide::mul_small(u[1], cross2(v[0], w[2], v[2], w[0])))
        .add(Wide::mul_small(u[2], cross2(v[0], w[1], v[1], w[0])));
    Some(det.signum())
}

/// Sign of the in-sphere determinant: positive when `e` is strictly inside the sphere of the
/// positive tetrahedron abcd, negative outside, zero on it (the expansion of the floating-point
/// filter, evaluated exactly).
pub fn insphere(
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
    d: &Vector3<f64>,
    e: &Vector3<f64>,
) -> Option<f64> {
    let [a, b, c, d, e] = integer_points::<5, 15>([a, b, c, d, e])?;
    let (p, q, r, s) = (minus(a, e), minus(b, e), minus(c, e), minus(d, e));
    let ab = cross2(p[0], q[1], q[0], p[1]);
    let bc = cross2(q[0], r[1], r[0], q[1]);
    let cd = cross2(r[0], s[1], s[0], r[1]);
    let da = cross2(s[0], p[1], p[0], s[1]);
    let ac = cross2(p[0], r[1], r[0], p[1]);
    let bd = cross2(q[0], s[1], s[0], q[1]);
    let m = Wide::mul_small;
    let abc = m(p[2], bc).sub(m(q[2], ac)).add(m(r[2], ab));
    let bcd = m(q[2], cd).sub(m(r[2], bd)).add(m(s[2], bc));
    let cda = m(r[2], da).add(m(s[2], ac)).add(m(p[2], cd));
    let dab = m(s[2], ab).add(m(p[2], bd)).add(m(q[2], da));
    // Each square below 2^126, their sum below 2^128.
    let lift = |v: [i64; 3]| v.iter().map(|&x| x.unsigned_abs() as u128 * x.unsigned_abs() as u128).sum::<u128>();
    let det = dab
        .mul_unsigned(lift(r))
        .sub(abc.mul_unsigned(lift(s)))
        .sub(cda.mul_unsigned(lift(q)))
        .add(bcd.mul_unsigned(lift(p)));
    Some(det.signum())
}

/// Sign of the in-circle determinant: positive when `d` is strictly inside the circle of the
/// counter-clockwise triangle abc, negative outside, zero on it (as Shewchuk's `incircle`).
pub fn incircle(a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>, d: &Vector2<f64>) -> Option<f64> {
    let n = scaled([a.x, a.y, b.x, b.y, c.x, c.y, d.x, d.y])?;
    let (adx, ady) = (n[0] - n[6], n[1] - n[7]);
    let (bdx, bdy) = (n[2] - n[6], n[3] - n[7]);
    let (cdx, cdy) = (n[4] - n[6], n[5] - n[7]);
    // Each square below 2^126, their sum below 2^127; each minor below 2^127.
    let lift = |x: i64, y: i64| {
        x.unsigned_abs() as u128 * x.unsigned_abs() as u128 + y.unsigned_abs() as u128 * y.unsigned_abs() as u128
    };
    let det = Wide::mul_wide(lift(adx, ady), cross2(bdx, cdy, cdx, bdy))
        .add(Wide::mul_wide(lift(bdx, bdy), cross2(cdx, ady, adx, cdy)))
        .add(Wide::mul_wide(lift(cdx, cdy), cross2(adx, bdy, bdx, ady)));
    Some(det.signum())
}

/// Whether Shewchuk's adaptive predicates (the `robust` crate) are exact for these
/// coordinates: they are when no operation under- or overflows, and with every non-zero
/// |coordinate| within 2^-140..2^140 (about 7e-43 to 1e42) none does. Each coordinate is then
/// a multiple of 2^-192, so every product of up to five differences (the in-sphere
/// determinant's degree) and every term of its expansions is a multiple of 2^-960, which a
/// double holds to the last bit (subnormals included), and all stay below 2^720. Outside that
/// range the callers use [`big`].
#[inline(always)]
pub fn adaptive_is_exact(x: &[f64]) -> bool {
    x.iter().all(|&v| {
        let biased = ((v.to_bits() >> 52) & 0x7ff) as i32;
        v == 0.0 || (1023 - 140..=1023 + 140).contains(&biased)
    })
}

/// The same signs for any finite coordinates, in big integers: the points' coordinates scaled
/// together by their lowest power of two, as in [`scaled`], but without a width limit (a
/// double's binary orders span at most 2^-1074..2^1024). Slow (allocating), and needed only
/// for clouds at scales no physical scene has, or mixing magnitudes some 40 decimal orders
/// apart within one test; there they keep the tessellation exact where `robust` would
/// round to zero or overflow.
pub mod big {
    use nalgebra::{Vector2, Vector3};
    use num_bigint::{BigInt, Sign};

    /// The coordinates as integers `n` with `x = n 2^E` for the lowest `E` among them.
    fn integers<const K: usize>(x: [f64; K]) -> [BigInt; K] {
        let p = x.map(super::binary_parts);
        let lowest = p.iter().flatten().map(|&(_, e)| e).min().unwrap_or(0);
        p.map(|q| q.map_or_else(BigInt::default, |(m, e)| BigInt::from(m) << (e - lowest) as usize))
    }

    fn sign(x: &BigInt) -> f64 {
        match x.sign() {
            Sign::Minus => -1.0,
            Sign::NoSign => 0.0,
            Sign::Plus => 1.0,
        }
    }

    /// `a b' - b a'`.
    fn cross2(a: &BigInt, b2: &BigInt, b: &BigInt, a2: &BigInt) -> BigInt {
        a * b2 - b * a2
    }

    /// Sign of the orientation of the triangle abc, positive counter-clockwise (as `robust`'s
    /// `orient2d`).
    pub fn orient2(a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>) -> f64 {
        let [ax, ay, bx, by, cx, cy] = integers([a.x, a.y, b.x, b.y, c.x, c.y]);
        sign(&cross2(&(&ax - &cx), &(&by - &cy), &(&bx - &cx), &(&ay - &cy)))
    }

    /// Sign of the in-circle determinant (as [`super::incircle`]).
    pub fn incircle(a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>, d: &Vector2<f64>) -> f64 {
        let [ax, ay, bx, by, cx, cy, dx, dy] = integers([a.x, a.y, b.x, b.y, c.x, c.y, d.x, d.y]);
        let (adx, ady, bdx, bdy, cdx, cdy) = (&ax - &dx, &ay - &dy, &bx - &dx, &by - &dy, &cx - &dx, &cy - &dy);
        let lift = |x: &BigInt, y: &BigInt| x * x + y * y;
        let det = lift(&adx, &ady) * cross2(&bdx, &cdy, &cdx, &bdy)
            + lift(&bdx, &bdy) * cross2(&cdx, &ady, &adx, &cdy)
            + lift(&cdx, &cdy) * cross2(&adx, &bdy, &bdx, &ady);
        sign(&det)
    }

    /// The points' coordinates as integer triples, scaled together.
    fn triples<const P: usize, const K: usize>(p: [&Vector3<f64>; P]) -> [[BigInt; 3]; P] {
        let n = integers(super::flat::<P, K>(p));
        std::array::from_fn(|i| std::array::from_fn(|k| n[3 * i + k].clone()))
    }

    fn minus(p: &[BigInt; 3], q: &[BigInt; 3]) -> [BigInt; 3] {
        std::array::from_fn(|k| &p[k] - &q[k])
    }

    /// Sign of the orientation of the tetrahedron abcd, positive right-handed (as
    /// [`super::orient3`]).
    pub fn orient3(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
        let [a, b, c, d] = triples::<4, 12>([a, b, c, d]);
        let (u, v, w) = (minus(&b, &a), minus(&c, &a), minus(&d, &a));
        let det = &u[0] * cross2(&v[1], &w[2], &v[2], &w[1]) - &u[1] * cross2(&v[0], &w[2], &v[2], &w[0])
            + &u[2] * cross2(&v[0], &w[1], &v[1], &w[0]);
        sign(&det)
    }

    /// Sign of the in-sphere determinant, positive when `e` is strictly inside the sphere of
    /// the positive tetrahedron abcd (as [`super::insphere`]).
    pub fn insphere(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>, e: &Vector3<f64>) -> f64 {
        let [a, b, c, d, e] = triples::<5, 15>([a, b, c, d, e]);
        let (p, q, r, s) = (minus(&a, &e), minus(&b, &e), minus(&c, &e), minus(&d, &e));
        let ab = cross2(&p[0], &q[1], &q[0], &p[1]);
        let bc = cross2(&q[0], &r[1], &r[0], &q[1]);
        let cd = cross2(&r[0], &s[1], &s[0], &r[1]);
        let da = cross2(&s[0], &p[1], &p[0], &s[1]);
        let ac = cross2(&p[0], &r[1], &r[0], &p[1]);
        let bd = cross2(&q[0], &s[1], &s[0], &q[1]);
        let abc = &p[2] * &bc - &q[2] * &ac + &r[2] * &ab;
        let bcd = &q[2] * &cd - &r[2] * &bd + &s[2] * &bc;
        let cda = &r[2] * &da + &s[2] * &ac + &p[2] * &cd;
        let dab = &s[2] * &ab + &p[2] * &bd + &q[2] * &da;
        let lift = |v: &[BigInt; 3]| v.iter().map(|x| x * x).sum::<BigInt>();
        let det = dab * lift(&r) - abc * lift(&s) - cda * lift(&q) + bcd * lift(&p);
        sign(&det)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c3(p: &Vector3<f64>) -> robust::Coord3D<f64> {
        robust::Coord3D { x: p.x, y: p.y, z: p.z }
    }

    /// A small deterministic generator (xorshift).
    struct Rng(u64);
    impl Rng {
        fn unit(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// `P` points in `N` dimensions of one of four kinds (by `trial % 4`): random; lattice
    /// points of a cell-centred fill, computed as the scenes compute them (co-spherical and
    /// coplanar sets everywhere); lattice points one rounding away from that.
    fn sample<const N: usize, const P: usize>(rng: &mut Rng, trial: usize) -> [[f64; N]; P] {
        const H: f64 = 0.0073;
        let origin: [f64; N] = std::array::from_fn(|k| {
            let u = rng.unit();
            [u - 0.2, u * 0.6, u * 0.3][k]
        });
        std::array::from_fn(|_| match trial % 4 {
            0 => std::array::from_fn(|_| rng.unit()),
            1 | 2 => std::array::from_fn(|_| -0.011 + ((rng.unit() * 3.0).floor() + 0.5) * H),
            _ => {
                let p: [f64; N] = std::array::from_fn(|k| origin[k] + (rng.unit() * 3.0).floor() * H);
                p.map(|x| if rng.unit() < 0.2 { f64::from_bits(x.to_bits() + 1) } else { x })
            }
        })
    }

    /// -1, 0 or 1 (where `f64::signum` gives 1 for zero).
    fn sign(x: f64) -> f64 {
        if x == 0.0 { 0.0 } else { x.signum() }
    }

    /// Our orientation and in-sphere signs agree with Shewchuk's (via `robust`: its orientation
    /// is positive for left-handed tetrahedra, its in-sphere test expects that orientation).
    fn check(pts: &[Vector3<f64>; 5]) -> bool {
        let [a, b, c, d, e] = pts;
        let o = -robust::orient3d(c3(a), c3(b), c3(c), c3(d));
        let s = -robust::insphere(c3(a), c3(b), c3(c), c3(d), c3(e));
        let (Some(oi), Some(si)) = (orient3(a, b, c, d), insphere(a, b, c, d, e)) else {
            return false;
        };
        assert_eq!(oi, sign(o), "orientation of {pts:?}");
        assert_eq!(si, sign(s), "in-sphere of {pts:?}");
        true
    }

    #[test]
    fn integer_signs_agree_with_the_adaptive_predicates() {
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        let (mut decided, mut zeros) = (0, 0);
        for trial in 0..20_000 {
            let pts = sample::<3, 5>(&mut rng, trial).map(Vector3::from);
            if check(&pts) {
                decided += 1;
                let s = robust::insphere(c3(&pts[0]), c3(&pts[1]), c3(&pts[2]), c3(&pts[3]), c3(&pts[4]));
                zeros += (s == 0.0) as usize;
            }
        }
        eprintln!("3D: {decided} of 20,000 sets decided in integers, {zeros} exact zeros");
        // Nearly every set fits in 62 bits, and the lattice sets are often exact zeros.
        assert!(decided > 19_000, "decided {decided}");
        assert!(zeros > 2_000, "exact zeros {zeros}");
    }

    #[test]
    fn integer_in_circle_signs_agree_with_the_adaptive_predicate() {
        let c2 = |p: &Vector2<f64>| robust::Coord { x: p.x, y: p.y };
        let mut rng = Rng(0x2545_F491_4F6C_DD1D);
        let (mut decided, mut zeros) = (0, 0);
        for trial in 0..20_000 {
            let pts = sample::<2, 4>(&mut rng, trial).map(Vector2::from);
            let [a, b, c, d] = &pts;
            let s = robust::incircle(c2(a), c2(b), c2(c), c2(d));
            if let Some(si) = incircle(a, b, c, d) {
                assert_eq!(si, sign(s), "in-circle of {pts:?}");
                decided += 1;
                zeros += (s == 0.0) as usize;
            }
        }
        eprintln!("2D: {decided} of 20,000 sets decided in integers, {zeros} exact zeros");
        assert!(decided > 19_000, "decided {decided}");
        assert!(zeros > 2_000, "exact zeros {zeros}");
    }

    #[test]
    fn coordinates_spanning_too_many_binary_orders_are_left_to_the_adaptive_predicate() {
        let a = Vector3::new(1e-30, 0.0, 0.0);
        let (b, c, d) = (Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0), Vector3::new(0.0, 0.0, 1.0));
        assert_eq!(orient3(&a, &b, &c, &d), None);
        assert_eq!(insphere(&a, &b, &c, &d, &Vector3::new(0.5, 0.5, 0.5)), None);
        // Zeros, negative zeros and exact powers of two are fine.
        let o = Vector3::new(-0.0, 0.0, 0.0);
        assert_eq!(orient3(&o, &b, &c, &d), Some(1.0));
        assert_eq!(insphere(&o, &b, &c, &d, &Vector3::new(1.0, 1.0, 1.0)), Some(0.0));
        assert_eq!(insphere(&o, &b, &c, &d, &Vector3::new(0.5, 0.5, 0.5)), Some(1.0));
        assert_eq!(insphere(&o, &b, &c, &d, &Vector3::new(2.0, 2.0, 2.0)), Some(-1.0));
        assert_eq!(orient3(&o, &b, &c, &Vector3::new(f64::NAN, 0.0, 0.0)), None);
        let (p, q, r) = (Vector2::new(1e-30, 0.0), Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0));
        assert_eq!(incircle(&p, &q, &r, &Vector2::new(0.5, 0.5)), None);
        assert_eq!(incircle(&Vector2::new(0.0, -0.0), &q, &r, &Vector2::new(1.0, 1.0)), Some(0.0));
        assert_eq!(incircle(&Vector2::new(0.0, -0.0), &q, &r, &Vector2::new(0.5, 0.5)), Some(1.0));
    }

    /// Coordinates spanning exactly the 62 binary orders allowed (1 and about 2^62), so that the
    /// differences, minors, lifts and sums come near the bounds of their integer types.
    #[test]
    fn the_widest_coordinates_that_fit_give_the_adaptive_predicates_signs() {
        let c2 = |p: &Vector2<f64>| robust::Coord { x: p.x, y: p.y };
        let m = ((1u64 << 53) - 1) as f64 * 512.0; // 2^62 - 2^9
        let values = [0.0, 1.0, -1.0, m, -m, m / 2.0, -m / 2.0, m - 512.0, 3.0, -m + 1536.0];
        let mut rng = Rng(0x1234_5678_9ABC_DEF1);
        let mut pick = || values[(rng.unit() * values.len() as f64) as usize];
        let mut nonzero = 0;
        for _ in 0..20_000 {
            let pts: [Vector3<f64>; 5] = std::array::from_fn(|_| Vector3::new(pick(), pick(), pick()));
            assert!(check(&pts), "{pts:?} fits in 62 bits");
            let [a, b, c, d] = [0, 1, 2, 3].map(|i| Vector2::new(pts[i].x, pts[i].y));
            let s = robust::incircle(c2(&a), c2(&b), c2(&c), c2(&d));
            assert_eq!(incircle(&a, &b, &c, &d), Some(sign(s)), "{a} {b} {c} {d}");
            nonzero += (s != 0.0) as usize;
        }
        assert!(nonzero > 10_000, "{nonzero} in-circle tests decided a side");
        // One binary order more does not fit.
        let (o, x) = (Vector3::new(0.5, 0.0, 0.0), Vector3::new(m, 0.0, 0.0));
        assert_eq!(orient3(&o, &x, &Vector3::new(0.0, m, 0.0), &Vector3::new(0.0, 0.0, m)), None);
        // Subnormal or huge coordinates are left to the adaptive predicates too.
        let big = 2f64.powi(1023);
        let axes = [Vector3::new(big, 0.0, 0.0), Vector3::new(0.0, big, 0.0), Vector3::new(0.0, 0.0, big)];
        assert_eq!(orient3(&Vector3::zeros(), &axes[0], &axes[1], &axes[2]), None);
        let tiny = Vector3::new(5e-324, 0.0, 0.0);
        assert_eq!(orient3(&tiny, &axes[0], &axes[1], &axes[2]), None);
    }

    #[test]
    fn wide_arithmetic_matches_i128_where_it_fits() {
        let vals = [0i64, 1, -1, 3, -7, i64::MAX / 2, -(i64::MAX / 2), 123_456_789_012_345];
        for &a in &vals {
            for &b in &vals {
                let w = Wide::mul_small(a, b as i128);
                let expect = a as i128 * b as i128;
                let low = w.0[0] as u128 | (w.0[1] as u128) << 64;
                assert_eq!(low as i128, expect);
                let ext = if expect < 0 { u64::MAX } else { 0 };
                assert!(w.0[2..].iter().all(|&l| l == ext), "{a} {b}: {w:?}");
                assert_eq!(w.signum(), (expect.signum()) as f64);
                assert_eq!(w.sub(w), Wide::ZERO);
            }
        }
        // (2^62 - 1) (2^126 - 1), about 2^188 in magnitude, both signs.
        let big = Wide::mul_small((1 << 62) - 1, (1i128 << 126) - 1);
        assert_eq!(big.mul_unsigned(u128::MAX).signum(), 1.0);
        assert_eq!(big.negated().mul_unsigned(u128::MAX).signum(), -1.0);
        assert_eq!(big.negated().mul_unsigned(u128::MAX).add(big.mul_unsigned(u128::MAX)), Wide::ZERO);
        // Sums of three such minors and four such products (the bounds the predicates need).
        let three = big.add(big).add(big);
        assert_eq!(three.sub(big).sub(big), big);
        let four = three.mul_unsigned(u128::MAX).add(three.mul_unsigned(u128::MAX));
        assert_eq!(four.add(four).signum(), 1.0);
        assert_eq!(Wide::<6>::ZERO.sub(four.add(four)).signum(), -1.0);
    }

    /// The big-integer signs equal `robust`'s where `robust` is exact, on the random, lattice
    /// and near-lattice sets above (2D and 3D, every predicate).
    #[test]
    fn big_integer_signs_agree_with_the_adaptive_predicates() {
        let c2 = |p: &Vector2<f64>| robust::Coord { x: p.x, y: p.y };
        let mut rng = Rng(0xD1B5_4A32_D192_ED03);
        let mut zeros = [0usize; 4];
        for trial in 0..4_000 {
            let [a, b, c, d, e] = sample::<3, 5>(&mut rng, trial).map(Vector3::from);
            let o = sign(-robust::orient3d(c3(&a), c3(&b), c3(&c), c3(&d)));
            let s = sign(-robust::insphere(c3(&a), c3(&b), c3(&c), c3(&d), c3(&e)));
            assert_eq!(big::orient3(&a, &b, &c, &d), o, "orientation of {a:?} {b:?} {c:?} {d:?}");
            assert_eq!(big::insphere(&a, &b, &c, &d, &e), s, "in-sphere of {a:?} {b:?} {c:?} {d:?} {e:?}");
            let [p, q, r, t] = sample::<2, 4>(&mut rng, trial).map(Vector2::from);
            let o2 = sign(robust::orient2d(c2(&p), c2(&q), c2(&r)));
            let s2 = sign(robust::incircle(c2(&p), c2(&q), c2(&r), c2(&t)));
            assert_eq!(big::orient2(&p, &q, &r), o2, "orientation of {p:?} {q:?} {r:?}");
            assert_eq!(big::incircle(&p, &q, &r, &t), s2, "in-circle of {p:?} {q:?} {r:?} {t:?}");
            for (z, v) in zeros.iter_mut().zip([o, s, o2, s2]) {
                *z += (v == 0.0) as usize;
            }
        }
        // The lattice sets make exact zeros of every predicate.
        assert!(zeros.iter().all(|&z| z > 200), "exact zeros {zeros:?}");
    }

    /// A power of two scales every determinant by a power of two, so the signs of the full
    /// predicates (filters, integers, adaptive or big) must not change with it, down to
    /// subnormal coordinates and up to 1e300; `robust` alone rounds to zero or overflows there.
    /// (2^200 and 2^205 put the filters' in-sphere products near the largest double.)
    #[test]
    fn predicate_signs_do_not_change_with_the_scale() {
        use crate::math::{D2, D3, Dim};
        let mut rng = Rng(0x94D0_49BB_1331_11EB);
        let mut beyond_robust = 0;
        for trial in 0..1_500 {
            let p3 = sample::<3, 5>(&mut rng, trial).map(Vector3::from);
            let p2 = sample::<2, 4>(&mut rng, trial).map(Vector2::from);
            let signs3 = |p: &[Vector3<f64>; 5]| {
                let r: Vec<&Vector3<f64>> = p.iter().collect();
                (sign(D3::orient(&r[..4])), sign(D3::insphere(&r[..4], r[4])))
            };
            let signs2 = |p: &[Vector2<f64>; 4]| {
                let r: Vec<&Vector2<f64>> = p.iter().collect();
                (sign(D2::orient(&r[..3])), sign(D2::insphere(&r[..3], r[3])))
            };
            let (o3, s3) = signs3(&p3);
            let (o2, s2) = signs2(&p2);
            for k in [-1040, -1000, -700, -300, -150, 150, 200, 205, 300, 700, 990] {
                let f = 2f64.powi(k);
                // Only exact scalings (a subnormal result may lose bits).
                let exact = |v: f64| (v * f) / f == v;
                if p3.iter().all(|q| q.iter().all(|&v| exact(v))) {
                    let q3 = p3.map(|q| q * f);
                    assert_eq!(signs3(&q3), (o3, s3), "3D {p3:?} scaled by 2^{k}");
                    let c = q3.iter().flat_map(|q| q.iter().copied()).collect::<Vec<_>>();
                    beyond_robust += !adaptive_is_exact(&c) as usize;
                }
                if p2.iter().all(|q| q.iter().all(|&v| exact(v))) {
                    assert_eq!(signs2(&p2.map(|q| q * f)), (o2, s2), "2D {p2:?} scaled by 2^{k}");
                }
            }
        }
        assert!(beyond_robust > 5_000, "{beyond_robust} scaled sets beyond robust's range");
    }
}
