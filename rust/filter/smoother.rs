//! Rauch-Tung-Striebel smoothing of the 21-state error-state filter.
//!
//! The forward filter records a *node* at every epoch where it updated: the transition Phi
//! accumulated since the previous node, P before and after the updates, the correction fed
//! back, and the corrected navigation state. The backward pass then runs the RTS recursion on
//! the error state, which the feedback keeps at zero after every update:
//!
//!   e_s-(k+1) = e_s+(k+1) + dx(k+1)                 (smoothed error about the prior state)
//!   C_k       = P+(k) Phi^T P-(k+1)^-1
//!   e_s+(k)   = C_k e_s-(k+1),   P_s(k) = P+(k) + C_k (P_s(k+1) - P-(k+1)) C_k^T
//!
//! and the smoothed state is the forward state corrected by e_s. Epochs between nodes
//! (IMU epochs, or an outage) are smoothed by re-running the forward propagation from the
//! node before them and sweeping the adjoint back: e_s(j) = P(j) Phi(k+1, j)^T lambda with
//! lambda = P-(k+1)^-1 e_s-(k+1). A heading reset is a barrier the smoother does not cross.
//!
//! Nodes are stored in memory up to a limit, then spilled in fixed-size records to a file.

use super::gins::{corrected, GinsFilter, Mat21, Vec21, N};
use super::transition::{dense_phi, TransitionRows};
use crate::error::{CoreError, CoreResult};
use crate::ins::imu::ImuSample;
use crate::ins::state::NavState;
use nalgebra::{Vector3, UnitQuaternion, Quaternion};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::PathBuf;

/// One update epoch of the forward filter.
#[derive(Clone, Debug)]
pub struct Node {
    pub t: f64,
    /// transition from the previous node to this one
    pub phi: Box<[[f64; N]; N]>,
    pub p_prior: Mat21,
    pub p_post: Mat21,
    /// total correction fed back at this epoch
    pub dx: Vec21,
    pub nav: NavState,
    pub sensors: [f64; 12],
    /// the compensated interval before the node (coning history for a re-run)
    pub prev: ImuSample,
    /// IMU row being processed when the node was made
    pub imu_row: usize,
    /// a heading reset happened since the previous node: no smoothing across
    pub barrier: bool,
}

const REC_LEN: usize = 1 + N * N * 3 + N + 10 + 12 + 8 + 2; // f64 values per record

impl Node {
    fn encode(&self, out: &mut Vec<f64>) {
        out.push(self.t);
        for r in self.phi.iter() {
            out.extend_from_slice(r);
        }
        out.extend_from_slice(self.p_prior.as_slice());
        out.extend_from_slice(self.p_post.as_slice());
        out.extend_from_slice(self.dx.as_slice());
        out.extend_from_slice(self.nav.llh.as_slice());
        out.extend_from_slice(self.nav.v_ned.as_slice());
        let q = self.nav.q_nb.quaternion();
        out.extend_from_slice(&[q.w, q.i, q.j, q.k]);
        out.extend_from_slice(&self.sensors);
        out.extend_from_slice(&[self.prev.t, self.prev.dt]);
        out.extend_from_slice(self.prev.dtheta.as_slice());
        out.extend_from_slice(self.prev.dvel.as_slice());
        out.push(self.imu_row as f64);
        out.push(if self.barrier { 1.0 } else { 0.0 });
    }

    fn decode(v: &[f64]) -> Node {
        let mut i = 0usize;
        let mut take = |n: usize| {
            let s = &v[i..i + n];
            i += n;
            s
        };
        let t = take(1)[0];
        let mut phi = Box::new([[0.0; N]; N]);
        for r in phi.iter_mut() {
            r.copy_from_slice(take(N));
        }
        let p_prior = Mat21::from_column_slice(take(N * N));
        let p_post = Mat21::from_column_slice(take(N * N));
        let dx = Vec21::from_column_slice(take(N));
        let llh = Vector3::from_column_slice(take(3));
        let v_ned = Vector3::from_column_slice(take(3));
        let q = take(4);
        let q_nb = UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3]));
        let mut sensors = [0.0; 12];
        sensors.copy_from_slice(take(12));
        let pt = take(2);
        let prev = ImuSample { t: pt[0], dt: pt[1], dtheta: Vector3::from_column_slice(take(3)), dvel: Vector3::from_column_slice(take(3)) };
        let tail = take(2);
        Node { t, phi, p_prior, p_post, dx, nav: NavState { llh, v_ned, q_nb }, sensors, prev, imu_row: tail[0] as usize, barrier: tail[1] != 0.0 }
    }
}

/// Nodes in time order: in memory up to `max_in_memory`, the older ones spilled to a file.
pub struct NodeStore {
    mem: Vec<Node>,
    max_in_memory: usize,
    spill_dir: Option<PathBuf>,
    file: Option<(File, PathBuf)>,
    on_disk: usize,
}

impl NodeStore {
    pub fn new(max_in_memory: usize, spill_dir: Option<PathBuf>) -> Self {
        NodeStore { mem: Vec::new(), max_in_memory: max_in_memory.max(16), spill_dir, file: None, on_disk: 0 }
    }

    pub fn len(&self) -> usize {
        self.on_disk + self.mem.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn spilled(&self) -> usize {
        self.on_disk
    }

    pub fn push(&mut self, n: Node) -> CoreResult<()> {
        self.mem.push(n);
        if self.mem.len() >= self.max_in_memory {
            self.spill()?;
        }
        Ok(())
    }

    fn spill(&mut self) -> CoreResult<()> {
        if self.file.is_none() {
            let dir = self.spill_dir.clone().unwrap_or_else(std::env::temp_dir);
            let path = dir.join(format!("givnav-smoother-{}-{:p}.bin", std::process::id(), self as *const _));
            let f = File::options().create(true).truncate(true).read(true).write(true).open(&path)
                .map_err(|e| CoreError::Data(format!("smoother: cannot create the spill file {}: {e}", path.display())))?;
            self.file = Some((f, path));
        }
        let (f, path) = self.file.as_mut().expect("opened above");
        let mut buf = Vec::with_capacity(self.mem.len() * REC_LEN);
        for n in &self.mem {
            n.encode(&mut buf);
        }
        let bytes: Vec<u8> = buf.iter().flat_map(|v| v.to_le_bytes()).collect();
        f.seek(SeekFrom::End(0)).and_then(|_| f.write_all(&bytes))
            .map_err(|e| CoreError::Data(format!("smoother: writing {} failed: {e}", path.display())))?;
        self.on_disk += self.mem.len();
        self.mem.clear();
        Ok(())
    }

    /// Node `i` (0-based, time order).
    pub fn get(&mut self, i: usize) -> CoreResult<Node> {
        if i >= self.on_disk {
            return Ok(self.mem[i - self.on_disk].clone());
        }
        let (f, path) = self.file.as_mut().expect("nodes on disk have a file");
        let mut bytes = vec![0u8; REC_LEN * 8];
        f.seek(SeekFrom::Start((i * REC_LEN * 8) as u64)).and_then(|_| f.read_exact(&mut bytes))
            .map_err(|e| CoreError::Data(format!("smoother: reading {} failed: {e}", path.display())))?;
        let v: Vec<f64> = bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect();
        Ok(Node::decode(&v))
    }
}

impl Drop for NodeStore {
    fn drop(&mut self) {
        if let Some((_, path)) = self.file.take() {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// A smoothed epoch: navigation state, sensor errors and the error-state std.
#[derive(Clone, Debug)]
pub struct SmoothedEpoch {
    pub t: f64,
    pub nav: NavState,
    pub sensors: [f64; 12],
    pub std: Vec21,
}

fn solve_spd(a: &Mat21, b: &Mat21) -> Option<Mat21> {
    if let Some(ch) = a.cholesky() {
        return Some(ch.solve(b));
    }
    a.lu().solve(b)
}

fn apply(nav: &NavState, sensors: &[f64; 12], e: &Vec21) -> (NavState, [f64; 12]) {
    let mut s = *sensors;
    for i in 0..12 {
        s[i] += e[9 + i];
    }
    (corrected(nav, e), s)
}

fn std_of(p: &Mat21) -> Vec21 {
    Vec21::from_iterator((0..N).map(|i| p[(i, i)].max(0.0).sqrt()))
}

/// What the backward pass hands to the caller per node (in reverse time order): the node,
/// its smoothed error (about the post-update state) and covariance, and the information
/// needed to smooth the epochs after it up to the next node: lambda = P-(k+1)^-1 e_s-(k+1)
/// and Delta = P-^-1 (P_s - P-) P-^-1 at k+1 (None after the last node or at a barrier).
pub struct BackwardStep {
    pub node: Node,
    pub e: Vec21,
    pub p_s: Mat21,
    pub next: Option<(Vec21, Mat21)>,
}

/// Runs the RTS recursion over the stored nodes from the last to the first, calling `visit`
/// for each node in reverse order.
pub fn backward(store: &mut NodeStore, mut visit: impl FnMut(BackwardStep) -> CoreResult<()>) -> CoreResult<()> {
    let n = store.len();
    if n == 0 {
        return Ok(());
    }
    let mut later = store.get(n - 1)?;
    let mut e_later = Vec21::zeros();
    let mut ps_later = later.p_post;
    visit(BackwardStep { node: later.clone(), e: e_later, p_s: ps_later, next: None })?;
    for k in (0..n - 1).rev() {
        let node = store.get(k)?;
        let step = if later.barrier {
            BackwardStep { e: Vec21::zeros(), p_s: node.p_post, next: None, node }
        } else {
            let phi = {
                let mut m = Mat21::zeros();
                for i in 0..N {
                    for j in 0..N {
                        m[(i, j)] = later.phi[i][j];
                    }
                }
                m
            };
            let e_prior = e_later + later.dx;
            // C^T = P-^-1 Phi P+
            let ct = solve_spd(&later.p_prior, &(phi * node.p_post));
            match ct {
                Some(ct) => {
                    let c = ct.transpose();
                    let e = c * e_prior;
                    let mut p_s = node.p_post + c * (ps_later - later.p_prior) * ct;
                    p_s = 0.5 * (p_s + p_s.transpose());
                    let ident = Mat21::identity();
                    let pinv = solve_spd(&later.p_prior, &ident).unwrap_or(ident * 0.0);
                    let lambda = pinv * e_prior;
                    let delta = pinv * (ps_later - later.p_prior) * pinv;
                    BackwardStep { e, p_s, next: Some((lambda, delta)), node }
                }
                None => BackwardStep { e: Vec21::zeros(), p_s: node.p_post, next: None, node },
            }
        };
        e_later = step.e;
        ps_later = step.p_s;
        later = step.node.clone();
        visit(step)?;
    }
    Ok(())
}

/// The smoothed states of the epochs `times` (increasing, all in (node.t, t_next]) between a
/// node and the next one, by re-running the forward propagation from the node over the IMU
/// rows and sweeping the adjoint back. `imu` is the whole log (7 columns), `kf` a filter with
/// the forward run's configuration.
pub fn between(kf_template: &GinsFilter, imu: &[f64], step: &BackwardStep, t_next: f64, times: &[f64]) -> CoreResult<Vec<SmoothedEpoch>> {
    let node = &step.node;
    let mut kf = kf_template.clone();
    kf.nav = node.nav;
    kf.p = node.p_post;
    kf.t = node.t;
    kf.prev = node.prev;
    kf.phi_acc = None;
    kf.set_sensors(&node.sensors);
    kf.record_transitions = Some(Vec::new());
    let rows = imu.len() / 7;
    let mut out: Vec<Pending> = Vec::with_capacity(times.len());
    // outputs inside the covariance block being accumulated (`cov_interval_s`), waiting for its end
    let mut waiting: Vec<usize> = Vec::new();
    let mut row = node.imu_row;
    let mut ti = 0usize;
    let mut piece: Option<ImuSample> = None;
    // on to t_next itself, as the forward run went, so that the transitions recorded here are
    // the blocks the forward run accumulated into the next node's Phi
    while row < rows && kf.t < t_next - 1e-12 {
        let r = &imu[row * 7..row * 7 + 7];
        if r[0] <= kf.t && piece.is_none() {
            row += 1;
            continue;
        }
        let t_prev = if row > 0 { imu[(row - 1) * 7] } else if rows > 1 { 2.0 * r[0] - imu[7] } else { r[0] - 1e-3 };
        let mut s = piece.take().unwrap_or(ImuSample {
            t: r[0],
            dt: r[0] - t_prev,
            dtheta: Vector3::new(r[1], r[2], r[3]),
            dvel: Vector3::new(r[4], r[5], r[6]),
        });
        if s.t - s.dt < kf.t - 1e-12 {
            s = s.split(kf.t).1;
        }
        let target = if ti < times.len() { times[ti].min(t_next) } else { t_next };
        let flushed = n_recorded(&kf);
        if target < s.t {
            let (a, b) = s.split(target);
            kf.propagate(&a);
            piece = Some(b);
        } else {
            kf.propagate(&s);
            row += 1;
        }
        if kf.t >= t_next - 1e-12 {
            kf.flush_cov(); // the forward run flushes before the next node's updates
        }
        if n_recorded(&kf) > flushed {
            for &w in &waiting {
                out[w].end = Some((kf.t, kf.p));
            }
            waiting.clear();
        }
        while ti < times.len() && times[ti] <= kf.t + 1e-9 {
            let open = kf.pending_cov_s();
            if open > 0.0 {
                waiting.push(out.len());
            }
            out.push(Pending { t: kf.t, nav: kf.nav, sensors: kf.sensors(), p: kf.p, n_applied: n_recorded(&kf), t_start: kf.t - open, end: None });
            ti += 1;
        }
    }
    let trans = kf.record_transitions.take().unwrap_or_default();
    let mut res = Vec::with_capacity(out.len());
    match &step.next {
        None => {
            for o in out {
                res.push(SmoothedEpoch { t: o.t, nav: o.nav, sensors: o.sensors, std: std_of(&o.p) });
            }
        }
        Some((lambda, delta)) => {
            // sweep the adjoint mu = Phi(k+1, j)^T lambda and Psi = Phi^T Delta Phi back
            let mut mu = *lambda;
            let mut psi = *delta;
            let mut idx = trans.len();
            let sweep_to = |n: usize, mu: &mut Vec21, psi: &mut Mat21, idx: &mut usize| {
                while *idx > n {
                    *idx -= 1;
                    let a: &TransitionRows = &trans[*idx];
                    *mu = a.transpose_times(mu);
                    let phi = dense_phi(a);
                    *psi = phi.transpose() * *psi * phi;
                }
            };
            for o in out.into_iter().rev() {
                let (e, ps) = match o.end {
                    // inside a covariance block: P is known at its two ends only, and the
                    // correction between them is taken linearly in time
                    Some((t_end, p_end)) if t_end > o.t_start => {
                        sweep_to(o.n_applied + 1, &mut mu, &mut psi, &mut idx);
                        let (e1, ps1) = (p_end * mu, p_end + p_end * psi * p_end);
                        sweep_to(o.n_applied, &mut mu, &mut psi, &mut idx);
                        let (e0, ps0) = (o.p * mu, o.p + o.p * psi * o.p);
                        let w = ((o.t - o.t_start) / (t_end - o.t_start)).clamp(0.0, 1.0);
                        (e0 + (e1 - e0) * w, ps0 + (ps1 - ps0) * w)
                    }
                    _ => {
                        sweep_to(o.n_applied, &mut mu, &mut psi, &mut idx);
                        (o.p * mu, o.p + o.p * psi * o.p)
                    }
                };
                let (nav_s, sens_s) = apply(&o.nav, &o.sensors, &e);
                res.push(SmoothedEpoch { t: o.t, nav: nav_s, sensors: sens_s, std: std_of(&ps) });
            }
            res.reverse();
        }
    }
    Ok(res)
}

/// An output epoch of `between` before its backward sweep: the state at it, P and the count of
/// transitions recorded when it was reached, the start of the covariance block it fell in,
/// and (once that block was applied) the block's end time and P.
struct Pending {
    t: f64,
    nav: NavState,
    sensors: [f64; 12],
    p: Mat21,
    n_applied: usize,
    t_start: f64,
    end: Option<(f64, Mat21)>,
}

fn n_recorded(kf: &GinsFilter) -> usize {
    kf.record_transitions.as_ref().map_or(0, |v| v.len())
}

/// The smoothed epoch of a node itself.
pub fn at_node(step: &BackwardStep) -> SmoothedEpoch {
    let (nav, sensors) = apply(&step.node.nav, &step.node.sensors, &step.e);
    SmoothedEpoch { t: step.node.t, nav, sensors, std: std_of(&step.p_s) }
}
