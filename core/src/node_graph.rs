//! The node graph of a mesh: which nodes share an element. Every sparse matrix of the implicit
//! schemes is laid out from it in linear time (the rows of a node's unknowns hold its
//! neighbours' unknowns in node order), and every element entry knows where it lands, so a mesh
//! that changes every step costs no sort of the assembly triplets.

use crate::math::Dim;
use crate::particles::ParticleId;

/// Sorted neighbour lists (each node included in its own) and the slots of element node pairs.
pub struct Graph {
    /// `nbr[ptr[u]..ptr[u + 1]]`: the neighbours of node `u`, ascending.
    pub ptr: Vec<u32>,
    /// Neighbour nodes.
    pub nbr: Vec<u32>,
    /// Per element, `V x V`: `slot[e V^2 + a V + b]` is the index in `nbr` of element node `b`
    /// in the list of element node `a`.
    pub slot: Vec<u32>,
}

impl Graph {
    /// The graph of `elements` over `nodes` particles.
    pub fn new<D: Dim>(elements: &[D::Simplex], nodes: usize) -> Self {
        let v = D::V;
        let (count, of) = crate::mesh::node_elements::<D>(elements, nodes);
        let mut ptr = vec![0u32; nodes + 1];
        let mut nbr = Vec::with_capacity(elements.len() * v * 2);
        // Each neighbour once (a mark per node), then the short list sorted; then the slots of
        // the node's elements' rows, from each neighbour's place in the list (no search).
        let mut mark = vec![u32::MAX; nodes];
        let mut at = vec![0u32; nodes];
        let mut slot = vec![0u32; elements.len() * v * v];
        for u in 0..nodes {
            let start = nbr.len();
            let around = &of[count[u] as usize..count[u + 1] as usize];
            // Branch-free: every node is written, and counted only when new (whether it is new
            // cannot be predicted: the branch missed often enough to be most of the time).
            nbr.resize(start + around.len() * v, 0);
            let mut len = start;
            for &e in around {
                for &w in elements[e as usize].as_ref() {
                    nbr[len] = w;
                    len += usize::from(mark[w as usize] != u as u32);
                    mark[w as usize] = u as u32;
                }
            }
            nbr.truncate(len);
            nbr[start..].sort_unstable();
            ptr[u + 1] = nbr.len() as u32;
            for (k, &w) in nbr[start..].iter().enumerate() {
                at[w as usize] = (start + k) as u32;
            }
            for &e in around {
                let ids = elements[e as usize].as_ref();
                let a = ids.iter().position(|&w| w as usize == u).expect("node of its element");
                let row = e as usize * v * v + a * v;
                for b in 0..v {
                    slot[row + b] = at[ids[b] as usize];
                }
            }
        }
        Self { ptr, nbr, slot }
    }

    /// The neighbours of node `u`.
    pub fn neighbours(&self, u: usize) -> &[u32] {
        &self.nbr[self.ptr[u] as usize..self.ptr[u + 1] as usize]
    }

    /// The pattern of the graph's square over `nodes` (closed: every node within two steps of
    /// one of them is one of them; `index[nodes[i]] = i`): list `i` holds, ascending and each
    /// once, the numbers `index[b]` of the nodes `b` within two steps of `nodes[i]`: its neighbours,
    /// and the neighbours of those for which `through` holds (the pattern of a product of two
    /// matrices laid out on the graph). Returned as compressed lists (`ptr`, `rows`).
    ///
    /// The relation is symmetric, so the lists gathered in any order and then transposed by
    /// counting come out sorted: no sort per list (sorting them was 5 % of a fractional-step
    /// dam-break step).
    pub fn square(&self, nodes: &[u32], index: &[u32], through: impl Fn(u32) -> bool) -> (Vec<usize>, Vec<u32>) {
        let mut mark = vec![u32::MAX; self.ptr.len() - 1];
        let (mut met_ptr, mut met) = (Vec::with_capacity(nodes.len() + 1), Vec::new());
        met_ptr.push(0);
        // A bound on the length of a node's list (before duplicates are dropped).
        let bound_of = |u: u32| -> usize {
            let nb = self.neighbours(u as usize);
            nb.iter().map(|&a| if through(a) { self.neighbours(a as usize).len() } else { 1 }).sum()
        };
        // Reserved to the sum of the bounds over `nodes`, so that the lists do not copy
        // themselves as they grow.
        let bounds: Vec<usize> = nodes.iter().map(|&u| bound_of(u)).collect();
        met.reserve(bounds.iter().sum());
        for (&u, &bound) in nodes.iter().zip(&bounds) {
            // Branch-free, as in `Graph::new`: each node is written, and kept only when new.
            let nb = self.neighbours(u as usize);
            let mut len = met.len();
            met.resize(len + bound, 0);
            let mut add = |b: u32| {
                met[len] = index[b as usize];
                len += usize::from(mark[b as usize] != u);
                mark[b as usize] = u;
            };
            // A node is its own neighbour, so `a`'s list adds `a` too.
            for &a in nb {
                if through(a) {
                    self.neighbours(a as usize).iter().for_each(|&b| add(b));
                } else {
                    add(a);
                }
            }
            met.truncate(len);
            met_ptr.push(met.len());
        }
        let mut ptr = vec![0usize; nodes.len() + 1];
        for &r in &met {
            ptr[r as usize + 1] += 1;
        }
        for i in 0..nodes.len() {
            ptr[i + 1] += ptr[i];
        }
        let mut next = ptr.clone();
        let mut rows = vec![0u32; met.len()];
        for i in 0..nodes.len() {
            for &r in &met[met_ptr[i]..met_ptr[i + 1]] {
                rows[next[r as usize]] = i as u32;
                next[r as usize] += 1;
            }
        }
        (ptr, rows)
    }

    /// For each entry `u -> w` of the lists, the index of the entry `w -> u` (the graph is
    /// symmetric). Row `w` meets the rows `u` in ascending order, so a cursor per row finds
    /// each without a search.
    pub fn transpose(&self) -> Vec<u32> {
        let mut next: Vec<u32> = self.ptr[..self.ptr.len() - 1].to_vec();
        self.nbr
            .iter()
            .map(|&w| {
                let k = next[w as usize];
                next[w as usize] += 1;
                k
            })
            .collect()
    }

    /// The index in `nbr` of node `b` in the list of node `a` (they must be neighbours).
    pub fn find(&self, a: usize, b: u32) -> usize {
        self.ptr[a] as usize + self.neighbours(a).binary_search(&b).expect("neighbours")
    }
}

/// Fill a remembered order may reach, as a multiple of the last minimum-degree order's, before
/// a new one is computed. Measured on the default dam break (fractional step, `passes = 1` to
/// 0.3 s, one thread, CPU time, fastest of 6 runs): AMD on every mesh 1.358 s; reuse up to
/// 1.2 x AMD's fill 1.321 s, 1.5 x 1.274 s (AMD on one mesh in five), 2.5 x 1.359 s. A reused
/// order's fill grows fast: particles that become neighbours join parts it eliminated apart.
pub const REORDER_FILL: f64 = 1.5;

/// The elimination order of one unknown per node (a pressure, a potential), kept by particle id
/// from one mesh to the next: the fill-reducing order (AMD) of a small mesh's matrix costs about
/// as much as its numeric factorisation, and the mesh changes little between steps, so the last
/// order serves until its fill has grown past [`REORDER_FILL`] times the last AMD order's.
/// (The monolithic LU does not use it: its nodes' order reused up to 1.0-1.5 x AMD's fill of
/// `A^T A` measured no faster on the dam break, since the LU's numeric cost grows with the
/// fill faster than AMD costs; nor does the volume correction, whose Poisson solve by Cholesky
/// in a remembered order measured as slow as its conjugate gradients.)
#[derive(Debug, Clone, Default)]
pub struct OrderMemory {
    /// The particles of the unknowns in elimination order.
    ids: Vec<ParticleId>,
    /// Factor entries per unknown with this order, and with the last AMD one.
    fill: f64,
    amd_fill: f64,
}

impl OrderMemory {
    /// Per particle (index into `ids`, which ascend), its place in the remembered order
    /// (`u32::MAX`: none), or `None` when there is nothing worth reusing (compute AMD's).
    pub fn rank(&self, ids: &[ParticleId]) -> Option<Vec<u32>> {
        if self.ids.is_empty() || self.fill > REORDER_FILL * self.amd_fill {
            return None;
        }
        let mut rank = vec![u32::MAX; ids.len()];
        for (k, id) in self.ids.iter().enumerate() {
            if let Ok(i) = ids.binary_search(id) {
                rank[i] = k as u32;
            }
        }
        Some(rank)
    }

    /// Appends the memory to a field's checkpoint state (ids are exact as f64 below 2^53): a
    /// resumed run factorises in the order an uninterrupted one does, so rounds alike.
    pub fn save(&self, out: &mut Vec<f64>) {
        out.push(self.ids.len() as f64);
        out.extend(self.ids.iter().map(|&i| i as f64));
        out.extend([self.fill, self.amd_fill]);
    }

    /// A memory from the front of `state` as [`Self::save`] wrote it, and the rest of `state`;
    /// `None` if it is too short.
    pub fn load(state: &[f64]) -> Option<(Self, &[f64])> {
        let (&n, rest) = state.split_first()?;
        let n = n as usize;
        let (ids, rest) = rest.split_at_checked(n)?;
        let (&[fill, amd_fill], rest) = rest.split_first_chunk::<2>()?;
        Some((Self { ids: ids.iter().map(|&i| i as ParticleId).collect(), fill, amd_fill }, rest))
    }

    /// Remembers the order a factorisation used: the particles of its unknowns in elimination
    /// order and its factor entries per unknown; `reused`: the order came from [`Self::rank`]
    /// (otherwise it was AMD's, the new reference fill).
    pub fn remember(&mut self, ids_in_order: Vec<ParticleId>, fill: f64, reused: bool) {
        self.amd_fill = if reused && !self.ids.is_empty() { self.amd_fill } else { fill };
        self.ids = ids_in_order;
        self.fill = fill;
    }
}

/// The unknowns of the nodes `nodes` (unknown `b` at node `nodes[b]`) in the order of their
/// nodes' `rank`; a node without one (new, or not meshed last step) goes right after its
/// lowest-ranked neighbour.
pub fn order_by_rank(graph: &Graph, nodes: &[u32], rank: &[u32]) -> Vec<usize> {
    let key = |u: usize| match rank[u] {
        u32::MAX => (graph.neighbours(u).iter().map(|&w| rank[w as usize]).min().unwrap_or(u32::MAX), 1u8),
        r => (r, 0),
    };
    let keys: Vec<(u32, u8)> = nodes.iter().map(|&u| key(u as usize)).collect();
    let mut order: Vec<usize> = (0..nodes.len()).collect();
    order.sort_unstable_by_key(|&b| (keys[b], b));
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_square_lists_second_neighbours_sorted_and_the_transpose_pairs_entries() {
        // A strip of four triangles over nodes 0-5.
        let elements = [[0u32, 1, 2], [1, 3, 2], [2, 3, 4], [3, 5, 4]];
        let graph = Graph::new::<crate::D2>(&elements, 6);
        let t = graph.transpose();
        for u in 0..6 {
            for (k, &w) in graph.neighbours(u).iter().enumerate() {
                let at = t[graph.ptr[u] as usize + k] as usize;
                assert_eq!((graph.nbr[at], at), (u as u32, graph.find(w as usize, u as u32)));
            }
        }
        // Through every node: node 0 reaches 3 and 4 through 1 and 2, not 5.
        let nodes: Vec<u32> = (0..6).collect();
        let (ptr, rows) = graph.square(&nodes, &nodes, |_| true);
        assert_eq!(&rows[ptr[0]..ptr[1]], &[0, 1, 2, 3, 4]);
        assert_eq!(&rows[ptr[5]..ptr[6]], &[1, 2, 3, 4, 5]);
        // Through node 2 only, numbered backwards: 0 (number 5) reaches 3 and 4 (2 and 1).
        let back: Vec<u32> = (0..6).rev().collect();
        let (ptr, rows) = graph.square(&back, &back, |a| a == 2);
        assert_eq!(&rows[ptr[5]..ptr[6]], &[1, 2, 3, 4, 5]);
        // Node 5 (number 0) has neighbours 3 and 4, neither passed through.
        assert_eq!(&rows[ptr[0]..ptr[1]], &[0, 1, 2]);
        for i in 0..6 {
            assert!(rows[ptr[i]..ptr[i + 1]].windows(2).all(|w| w[0] < w[1]));
        }
    }

    #[test]
    fn a_reused_order_places_new_nodes_after_their_lowest_ranked_neighbour() {
        // A strip of four triangles over nodes 0-5; node 5 is new, its neighbours 3 and 4.
        let elements = [[0u32, 1, 2], [1, 3, 2], [2, 3, 4], [3, 5, 4]];
        let graph = Graph::new::<crate::D2>(&elements, 6);
        let nodes: Vec<u32> = (0..6).collect();
        let rank = [4, 0, 3, 2, 1, u32::MAX];
        assert_eq!(order_by_rank(&graph, &nodes, &rank), vec![1, 4, 5, 3, 2, 0]);
        // The unknowns need not be at all nodes: the order is of their positions.
        assert_eq!(order_by_rank(&graph, &[0, 2, 4], &rank), vec![2, 1, 0]);
    }

    #[test]
    fn a_remembered_order_serves_until_its_fill_outgrows_amds() {
        let mut m = OrderMemory::default();
        assert_eq!(m.rank(&[1, 2, 3]), None, "nothing remembered yet");
        // AMD's order over particles 30, 10, 20.
        m.remember(vec![30, 10, 20], 4.0, false);
        // Particle 20 left, 40 is new: ranks by index into the ascending ids.
        assert_eq!(m.rank(&[10, 30, 40]), Some(vec![1, 0, u32::MAX]));
        // A reused order keeps AMD's fill as the reference, until it is too far above it.
        m.remember(vec![10, 30], 4.0 * REORDER_FILL, true);
        assert!(m.rank(&[10, 30]).is_some());
        m.remember(vec![10, 30], 4.0 * REORDER_FILL * 1.01, true);
        assert_eq!(m.rank(&[10, 30]), None);
        // A new AMD order is the new reference.
        m.remember(vec![10, 30], 7.0, false);
        assert!(m.rank(&[10, 30]).is_some());
    }
}
