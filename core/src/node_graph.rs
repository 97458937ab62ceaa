//! The node graph of a mesh: which nodes share an element. Every sparse matrix of the implicit
//! schemes is laid out from it in linear time (the rows of a node's unknowns hold its
//! neighbours' unknowns in node order), and every element entry knows where it lands, so a mesh
//! that changes every step costs no sort of the assembly triplets.

use crate::math::Dim;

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
        // Each neighbour once (a mark per node), then the short list sorted.
        let mut mark = vec![u32::MAX; nodes];
        for u in 0..nodes {
            let start = nbr.len();
            for &e in &of[count[u] as usize..count[u + 1] as usize] {
                for &w in elements[e as usize].as_ref() {
                    if mark[w as usize] != u as u32 {
                        mark[w as usize] = u as u32;
                        nbr.push(w);
                    }
                }
            }
            nbr[start..].sort_unstable();
            ptr[u + 1] = nbr.len() as u32;
        }
        let mut slot = vec![0u32; elements.len() * v * v];
        for (e, el) in elements.iter().enumerate() {
            let ids = el.as_ref();
            for a in 0..v {
                let (lo, hi) = (ptr[ids[a] as usize] as usize, ptr[ids[a] as usize + 1] as usize);
                for b in 0..v {
                    let k = nbr[lo..hi].binary_search(&ids[b]).expect("neighbour listed");
                    slot[e * v * v + a * v + b] = (lo + k) as u32;
                }
            }
        }
        Self { ptr, nbr, slot }
    }

    /// The neighbours of node `u`.
    pub fn neighbours(&self, u: usize) -> &[u32] {
        &self.nbr[self.ptr[u] as usize..self.ptr[u + 1] as usize]
    }

    /// Appends to `out`, ascending and each once, the nodes within two steps of `u`: its
    /// neighbours, and the neighbours of those for which `through` holds (the pattern of a
    /// product of two matrices laid out on the graph). `mark` has an entry per node, stamped
    /// with `u` on the way: `u32::MAX` or other nodes' stamps on entry.
    pub fn two_ring(&self, u: usize, through: impl Fn(u32) -> bool, mark: &mut [u32], out: &mut Vec<u32>) {
        let start = out.len();
        let mut add = |b: u32, out: &mut Vec<u32>| {
            if mark[b as usize] != u as u32 {
                mark[b as usize] = u as u32;
                out.push(b);
            }
        };
        for &a in self.neighbours(u) {
            add(a, out);
            if through(a) {
                for &b in self.neighbours(a as usize) {
                    add(b, out);
                }
            }
        }
        out[start..].sort_unstable();
    }

    /// The index in `nbr` of node `b` in the list of node `a` (they must be neighbours).
    pub fn find(&self, a: usize, b: u32) -> usize {
        self.ptr[a] as usize + self.neighbours(a).binary_search(&b).expect("neighbours")
    }
}
