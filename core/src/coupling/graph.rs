//! The coupling graph: which field runs when.
//!
//! Nodes are the scene's fields and transfer couplers; an edge `a -> b` means `a` writes an
//! attribute that `b` reads. Strongly connected parts (Tarjan) are cycles: each must be closed
//! by an iterated coupler whose interface attribute a member writes, and runs as an iterated
//! block in which that attribute comes from the accelerator (so edges out of it are dropped
//! when ordering the members). Everything else runs in topological order. Ties are broken by
//! declaration order, or by a seeded shuffle in the test mode that catches orders that are
//! right only by chance. Two writers of one attribute must be ordered by some path, otherwise
//! the result would depend on the tie-break: that is an error naming both and the attribute.

use crate::field::Access;
use crate::particles::AttrId;
use crate::spatial_sort::mix64;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

/// What a node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeKind {
    /// A field.
    Field,
    /// A transfer coupler.
    Transfer,
}

/// A node of the graph.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    /// Scene name.
    pub name: String,
    /// Field or transfer coupler.
    pub kind: NodeKind,
    /// Declared access.
    pub access: Access,
}

/// An iterated coupler: which attributes its accelerator drives.
#[derive(Debug, Clone, PartialEq)]
pub struct IteratedCoupler {
    /// Scene name.
    pub name: String,
    /// Interface attributes.
    pub interface: Vec<AttrId>,
}

/// One stage of the schedule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Stage {
    /// A node (index into the node list) run once.
    Single(usize),
    /// A cycle iterated by a coupler (index into the iterated list); members in run order.
    Iterated {
        /// The iterated coupler.
        coupler: usize,
        /// Node indices in the order they run within each iteration.
        members: Vec<usize>,
    },
}

/// Why the scene's fields cannot be scheduled.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// Two nodes write the same attribute and no dependency orders them.
    #[error(
        "`{a}` and `{b}` both write `{attr}` and nothing orders them: make one read what the other writes, or let one of them write another attribute"
    )]
    Unordered {
        /// First writer.
        a: String,
        /// Second writer.
        b: String,
        /// The attribute.
        attr: String,
    },
    /// A cycle that no iterated coupler closes.
    #[error("{} depend on each other through {}; add an iterated coupler over one of these attributes", list(.nodes), list(.attrs))]
    Cycle {
        /// The nodes of the cycle.
        nodes: Vec<String>,
        /// The attributes along it.
        attrs: Vec<String>,
    },
    /// An iterated coupler whose interface no cycle runs through.
    #[error(
        "iterated coupler `{coupler}` drives `{attr}`, but no cycle of fields runs through it (nothing both writes it and depends on its readers)"
    )]
    NoCycle {
        /// The coupler.
        coupler: String,
        /// Its interface attribute.
        attr: String,
    },
    /// Two iterated couplers on one cycle.
    #[error("iterated couplers `{a}` and `{b}` both close the cycle of {}; keep one", list(.nodes))]
    TwoCouplers {
        /// First coupler.
        a: String,
        /// Second coupler.
        b: String,
        /// The cycle's nodes.
        nodes: Vec<String>,
    },
    /// A name used twice.
    #[error("the name `{0}` is used by two fields or couplers; names must be unique")]
    DuplicateName(String),
}

fn list(v: &[String]) -> String {
    let q: Vec<String> = v.iter().map(|s| format!("`{s}`")).collect();
    match q.len() {
        0 => String::new(),
        1 => q[0].clone(),
        n => format!("{} and {}", q[..n - 1].join(", "), q[n - 1]),
    }
}

/// The order in which nodes run every step.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// Stages in run order.
    pub stages: Vec<Stage>,
    /// The nodes (as given).
    pub nodes: Vec<Node>,
    /// The iterated couplers (as given).
    pub iterated: Vec<IteratedCoupler>,
}

/// Edges `from -> to` with the attribute names that create them.
type Edges = BTreeMap<(usize, usize), BTreeSet<String>>;

fn edges(nodes: &[Node]) -> Edges {
    let mut e: Edges = BTreeMap::new();
    for (a, na) in nodes.iter().enumerate() {
        for w in &na.access.writes {
            for (b, nb) in nodes.iter().enumerate() {
                if a != b && nb.access.reads.iter().any(|r| r.name == w.name) {
                    e.entry((a, b)).or_default().insert(w.name.to_string());
                }
            }
        }
    }
    e
}

/// Strongly connected components (Tarjan), each sorted, in no particular order.
fn components(n: usize, adj: &[Vec<usize>]) -> Vec<Vec<usize>> {
    struct T<'a> {
        adj: &'a [Vec<usize>],
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        on: Vec<bool>,
        stack: Vec<usize>,
        next: usize,
        out: Vec<Vec<usize>>,
    }
    fn visit(t: &mut T, v: usize) {
        t.index[v] = Some(t.next);
        t.low[v] = t.next;
        t.next += 1;
        t.stack.push(v);
        t.on[v] = true;
        for &w in &t.adj[v] {
            match t.index[w] {
                None => {
                    visit(t, w);
                    t.low[v] = t.low[v].min(t.low[w]);
                }
                Some(iw) if t.on[w] => t.low[v] = t.low[v].min(iw),
                _ => {}
            }
        }
        if Some(t.low[v]) == t.index[v] {
            let mut c = Vec::new();
            while let Some(w) = t.stack.pop() {
                t.on[w] = false;
                c.push(w);
                if w == v {
                    break;
                }
            }
            c.sort_unstable();
            t.out.push(c);
        }
    }
    let mut t = T {
        adj,
        index: vec![None; n],
        low: vec![0; n],
        on: vec![false; n],
        stack: Vec::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in 0..n {
        if t.index[v].is_none() {
            visit(&mut t, v);
        }
    }
    t.out
}

/// Kahn's topological sort over `items` with edges `adj` (restricted to `items`), ties broken
/// by `key`. Returns `None` if a cycle remains.
fn topo(items: &[usize], adj: &dyn Fn(usize) -> Vec<usize>, key: &dyn Fn(usize) -> u64) -> Option<Vec<usize>> {
    let set: BTreeSet<usize> = items.iter().copied().collect();
    let mut indeg: BTreeMap<usize, usize> = items.iter().map(|&i| (i, 0)).collect();
    for &i in items {
        for j in adj(i) {
            if set.contains(&j) && j != i {
                *indeg.get_mut(&j).unwrap() += 1;
            }
        }
    }
    let mut ready: BTreeSet<(u64, usize)> = indeg.iter().filter(|(_, d)| **d == 0).map(|(&i, _)| (key(i), i)).collect();
    let mut out = Vec::new();
    while let Some(&(k, i)) = ready.iter().next() {
        ready.remove(&(k, i));
        out.push(i);
        for j in adj(i) {
            if set.contains(&j) && j != i {
                let d = indeg.get_mut(&j).unwrap();
                *d -= 1;
                if *d == 0 {
                    ready.insert((key(j), j));
                }
            }
        }
    }
    (out.len() == items.len()).then_some(out)
}

impl Schedule {
    /// Builds the schedule. `shuffle`: break ties between independent nodes with this seed
    /// instead of declaration order (a test mode).
    pub fn build(nodes: Vec<Node>, iterated: Vec<IteratedCoupler>, shuffle: Option<u64>) -> Result<Self, GraphError> {
        let mut names = BTreeSet::new();
        for n in nodes.iter().map(|n| &n.name).chain(iterated.iter().map(|c| &c.name)) {
            if !names.insert(n.clone()) {
                return Err(GraphError::DuplicateName(n.clone()));
            }
        }
        let n = nodes.len();
        let e = edges(&nodes);
        let mut adj = vec![Vec::new(); n];
        for &(a, b) in e.keys() {
            adj[a].push(b);
        }
        let key = |i: usize| match shuffle {
            None => i as u64,
            Some(seed) => mix64(seed ^ mix64(i as u64)),
        };
        // Components and their blocks.
        let comps = components(n, &adj);
        let mut comp_of = vec![0usize; n];
        for (k, c) in comps.iter().enumerate() {
            for &v in c {
                comp_of[v] = k;
            }
        }
        let mut block_coupler: Vec<Option<usize>> = vec![None; comps.len()];
        let mut stages_of_comp: Vec<Stage> = Vec::with_capacity(comps.len());
        let mut used_coupler = vec![false; iterated.len()];
        for (k, c) in comps.iter().enumerate() {
            if c.len() == 1 {
                stages_of_comp.push(Stage::Single(c[0]));
                continue;
            }
            // The iterated coupler whose interface a member writes.
            let closing: Vec<usize> = (0..iterated.len())
                .filter(|&j| {
                    iterated[j]
                        .interface
                        .iter()
                        .any(|a| c.iter().any(|&v| nodes[v].access.writes.iter().any(|w| w.name == a.name)))
                })
                .collect();
            let names: Vec<String> = c.iter().map(|&v| nodes[v].name.clone()).collect();
            let attrs: BTreeSet<String> = e
                .iter()
                .filter(|((a, b), _)| comp_of[*a] == k && comp_of[*b] == k)
                .flat_map(|(_, s)| s.iter().cloned())
                .collect();
            let j = match closing.as_slice() {
                [] => return Err(GraphError::Cycle { nodes: names, attrs: attrs.into_iter().collect() }),
                [j] => *j,
                [a, b, ..] => {
                    return Err(GraphError::TwoCouplers {
                        a: iterated[*a].name.clone(),
                        b: iterated[*b].name.clone(),
                        nodes: names,
                    });
                }
            };
            used_coupler[j] = true;
            block_coupler[k] = Some(j);
            // Order the members without the edges carried by the interface attributes.
            let interface: BTreeSet<String> = iterated[j].interface.iter().map(|a| a.name.to_string()).collect();
            let inner = |a: usize| -> Vec<usize> {
                adj[a]
                    .iter()
                    .copied()
                    .filter(|&b| comp_of[b] == k && e[&(a, b)].iter().any(|attr| !interface.contains(attr)))
                    .collect()
            };
            let members = topo(c, &inner, &key).ok_or_else(|| GraphError::Cycle {
                nodes: names.clone(),
                attrs: attrs.iter().filter(|a| !interface.contains(*a)).cloned().collect(),
            })?;
            stages_of_comp.push(Stage::Iterated { coupler: j, members });
        }
        if let Some(j) = used_coupler.iter().position(|u| !u) {
            let attr = iterated[j].interface.first().map(|a| a.name.to_string()).unwrap_or_default();
            return Err(GraphError::NoCycle { coupler: iterated[j].name.clone(), attr });
        }
        // Order the components.
        let comp_adj = |k: usize| -> Vec<usize> {
            let mut v: Vec<usize> =
                comps[k].iter().flat_map(|&a| adj[a].iter().map(|&b| comp_of[b])).filter(|&m| m != k).collect();
            v.sort_unstable();
            v.dedup();
            v
        };
        let comp_key = |k: usize| comps[k].iter().map(|&v| key(v)).min().unwrap_or(0);
        let all: Vec<usize> = (0..comps.len()).collect();
        let order = topo(&all, &comp_adj, &comp_key).expect("the condensation of a graph is acyclic");
        let stages: Vec<Stage> = order.into_iter().map(|k| stages_of_comp[k].clone()).collect();
        let s = Schedule { stages, nodes, iterated };
        s.check_writers(&adj, &comp_of)?;
        Ok(s)
    }

    /// Every pair of writers of one attribute must be ordered by a path (or share a block).
    fn check_writers(&self, adj: &[Vec<usize>], comp_of: &[usize]) -> Result<(), GraphError> {
        let n = self.nodes.len();
        let reach = |from: usize, to: usize| {
            let mut seen = vec![false; n];
            let mut stack = vec![from];
            while let Some(v) = stack.pop() {
                if v == to {
                    return true;
                }
                for &w in &adj[v] {
                    if !seen[w] {
                        seen[w] = true;
                        stack.push(w);
                    }
                }
            }
            false
        };
        let mut writers: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for (i, nd) in self.nodes.iter().enumerate() {
            for w in &nd.access.writes {
                writers.entry(w.name.to_string()).or_default().push(i);
            }
        }
        for (attr, ws) in writers {
            for x in 0..ws.len() {
                for y in x + 1..ws.len() {
                    let (a, b) = (ws[x], ws[y]);
                    if comp_of[a] != comp_of[b] && !reach(a, b) && !reach(b, a) {
                        return Err(GraphError::Unordered {
                            a: self.nodes[a].name.clone(),
                            b: self.nodes[b].name.clone(),
                            attr,
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// The schedule as text, one stage a line.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let attrs = |v: &[AttrId]| {
            if v.is_empty() {
                "-".to_string()
            } else {
                v.iter().map(|a| a.name.to_string()).collect::<Vec<_>>().join(", ")
            }
        };
        let describe = |i: usize| {
            let nd = &self.nodes[i];
            let kind = match nd.kind {
                NodeKind::Field => "field",
                NodeKind::Transfer => "coupler",
            };
            format!("{kind} `{}` (reads: {}; writes: {})", nd.name, attrs(&nd.access.reads), attrs(&nd.access.writes))
        };
        for (k, st) in self.stages.iter().enumerate() {
            match st {
                Stage::Single(i) => {
                    let _ = writeln!(s, "{}. {}", k + 1, describe(*i));
                }
                Stage::Iterated { coupler, members } => {
                    let c = &self.iterated[*coupler];
                    let _ = writeln!(
                        s,
                        "{}. iterated by coupler `{}` (interface: {}), each iteration:",
                        k + 1,
                        c.name,
                        attrs(&c.interface)
                    );
                    for (m, &i) in members.iter().enumerate() {
                        let _ = writeln!(s, "   {}.{} {}", k + 1, m + 1, describe(i));
                    }
                }
            }
        }
        s
    }

    /// The graph in Graphviz DOT: fields as boxes, couplers as ellipses, edges labelled with
    /// attributes, iterated blocks as clusters.
    pub fn to_dot(&self) -> String {
        let mut s = String::from("digraph schedule {\n  rankdir=LR;\n");
        let shape = |k: NodeKind| if k == NodeKind::Field { "box" } else { "ellipse" };
        for (k, st) in self.stages.iter().enumerate() {
            match st {
                Stage::Single(i) => {
                    let nd = &self.nodes[*i];
                    let _ = writeln!(s, "  n{i} [label=\"{}. {}\", shape={}];", k + 1, nd.name, shape(nd.kind));
                }
                Stage::Iterated { coupler, members } => {
                    let _ = writeln!(
                        s,
                        "  subgraph cluster_{k} {{\n    label=\"{}. iterated by {}\";\n    style=dashed;",
                        k + 1,
                        self.iterated[*coupler].name
                    );
                    for &i in members {
                        let nd = &self.nodes[i];
                        let _ = writeln!(s, "    n{i} [label=\"{}\", shape={}];", nd.name, shape(nd.kind));
                    }
                    s.push_str("  }\n");
                }
            }
        }
        for ((a, b), attrs) in edges(&self.nodes) {
            let _ = writeln!(s, "  n{a} -> n{b} [label=\"{}\"];", attrs.into_iter().collect::<Vec<_>>().join(", "));
        }
        s.push_str("}\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particles::{AttrId, AttrKind};
    use std::borrow::Cow;

    fn a(name: &'static str) -> AttrId {
        AttrId { name: Cow::Borrowed(name), kind: AttrKind::Scalar }
    }
    fn node(name: &str, reads: &[&'static str], writes: &[&'static str]) -> Node {
        Node {
            name: name.into(),
            kind: NodeKind::Field,
            access: Access::new(reads.iter().map(|r| a(r)), writes.iter().map(|w| a(w))),
        }
    }
    fn names(s: &Schedule) -> Vec<String> {
        s.stages
            .iter()
            .map(|st| match st {
                Stage::Single(i) => s.nodes[*i].name.clone(),
                Stage::Iterated { members, .. } => {
                    members.iter().map(|&i| s.nodes[i].name.clone()).collect::<Vec<_>>().join("+")
                }
            })
            .collect()
    }

    #[test]
    fn dependencies_order_the_nodes_whatever_the_declaration_order() {
        let nodes = vec![
            node("viscosity", &["temperature"], &["viscosity"]),
            node("fluid", &["viscosity"], &["velocity"]),
            node("thermal", &[], &["temperature"]),
        ];
        let s = Schedule::build(nodes.clone(), vec![], None).unwrap();
        assert_eq!(names(&s), ["thermal", "viscosity", "fluid"]);
        for seed in 0..20 {
            assert_eq!(
                names(&Schedule::build(nodes.clone(), vec![], Some(seed)).unwrap()),
                ["thermal", "viscosity", "fluid"]
            );
        }
        // Independent nodes: shuffling changes their order.
        let free = vec![node("a", &[], &["x"]), node("b", &[], &["y"]), node("c", &[], &["z"])];
        let orders: BTreeSet<Vec<String>> =
            (0..30).map(|seed| names(&Schedule::build(free.clone(), vec![], Some(seed)).unwrap())).collect();
        assert!(orders.len() > 1);
    }

    #[test]
    fn unordered_writers_are_an_error_naming_both_and_the_attribute() {
        let nodes = vec![node("fluid", &[], &["viscosity"]), node("thermal", &[], &["viscosity"])];
        let e = Schedule::build(nodes, vec![], None).unwrap_err();
        assert_eq!(e, GraphError::Unordered { a: "fluid".into(), b: "thermal".into(), attr: "viscosity".into() });
        assert!(e.to_string().contains("`fluid` and `thermal` both write `viscosity`"));
        // Ordered by a dependency: fine.
        let ok = vec![node("a", &[], &["v", "t"]), node("b", &["t"], &["v"])];
        assert!(Schedule::build(ok, vec![], None).is_ok());
    }

    #[test]
    fn cycles_need_an_iterated_coupler_and_become_blocks() {
        let nodes = vec![
            node("flow", &["area"], &["pressure"]),
            node("wall", &["pressure"], &["area"]),
            node("probe", &["pressure"], &["p_out"]),
        ];
        let e = Schedule::build(nodes.clone(), vec![], None).unwrap_err();
        assert!(
            matches!(&e, GraphError::Cycle { nodes, attrs } if nodes == &["flow", "wall"] && attrs == &["area", "pressure"]),
            "{e}"
        );
        let fsi = IteratedCoupler { name: "fsi".into(), interface: vec![a("area")] };
        let s = Schedule::build(nodes.clone(), vec![fsi.clone()], None).unwrap();
        // Within the block the accelerator provides `area`: flow runs first, the wall writes area last.
        assert_eq!(names(&s), ["flow+wall", "probe"]);
        assert!(s.to_text().contains("iterated by coupler `fsi`"));
        assert!(s.to_dot().contains("cluster_0"));
        let e = Schedule::build(vec![node("x", &[], &["area"])], vec![fsi.clone()], None).unwrap_err();
        assert!(matches!(e, GraphError::NoCycle { .. }));
        let two = vec![fsi.clone(), IteratedCoupler { name: "fsi2".into(), interface: vec![a("pressure")] }];
        assert!(matches!(Schedule::build(nodes.clone(), two, None), Err(GraphError::TwoCouplers { .. })));
        let dup = vec![node("x", &[], &[]), node("x", &[], &[])];
        assert!(matches!(Schedule::build(dup, vec![], None), Err(GraphError::DuplicateName(_))));
    }
}
