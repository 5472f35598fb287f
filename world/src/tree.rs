//! Communication trees: channel filters count information twice around a loop, so loops are refused.

/// Checks that `edges` over `nodes` nodes form a forest (no cycle, no self-loop, no unknown node).
pub fn check_tree(nodes: usize, edges: &[(usize, usize)]) -> Result<(), String> {
    let mut parent: Vec<usize> = (0..nodes).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for &(a, b) in edges {
        if a >= nodes || b >= nodes || a == b {
            return Err(format!("edge ({a}, {b}) does not join two different nodes of {nodes}"));
        }
        let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
        if ra == rb {
            return Err(format!(
                "edge ({a}, {b}) closes a cycle: channel filters need a tree (no loops), or information is counted twice"
            ));
        }
        parent[ra] = rb;
    }
    Ok(())
}
