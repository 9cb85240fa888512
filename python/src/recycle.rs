//! Observation arrays given out again once nothing outside holds them.
//!
//! By default every observation `env.step` returns is the caller's own: an
//! array no later step writes while anyone holds a reference to it.
//! Making a new array per agent per step is most of what a step's objects
//! cost (numpy's array object, its shape and its data), so each patient
//! has two arrays that its observations alternate between. The one given
//! out the time before last is written again in place only if this pool
//! holds its one reference, and it is as it was made (nobody resized,
//! reshaped, recast, froze or weakly referenced it). A caller that still
//! holds it (kept it in a list, a view of it, a memoryview) gets a new
//! one, and the old one stays theirs, unchanged. Two, because the usual
//! loop (`obs, ... = env.step(actions)`) still holds the last step's
//! observations while the next step is made. What shows: the pool keeps
//! each patient's last two arrays alive (a weak reference to one let go
//! does not die until its slot is next used, and `sys.getrefcount` counts
//! the pool), and memory reached by raw address only, never by a
//! reference, may be written again, as freed memory may be.

use numpy::npyffi::objects::_PyArray_GET_ITEM_DATA;
use numpy::{PyArray1, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// An array this pool made, and what it was made as.
#[derive(Debug)]
struct Made {
    array: Py<PyArray1<f64>>,
    data: usize,
    descr: usize,
    flags: i32,
}

/// Each patient's last two observation arrays.
#[derive(Debug)]
pub struct Pool {
    slots: Vec<[Option<Made>; 2]>,
    /// Per patient, the slot its next observation goes to.
    next: Vec<u8>,
    /// An observation's length.
    len: usize,
    /// Observations given in an array made before / in a new array.
    pub reused: u64,
    pub made: u64,
}

impl Pool {
    pub fn new(n: usize, len: usize) -> Pool {
        Pool {
            slots: (0..n).map(|_| [None, None]).collect(),
            next: vec![0; n],
            len,
            reused: 0,
            made: 0,
        }
    }

    /// Patient `i`'s next observation, written by `observe` (which sets
    /// every element) into the array its last but one was given in if
    /// nothing else holds that, else into a new one. Borrowed from the
    /// pool: whoever keeps it takes a reference of its own.
    pub fn give<'a, 'py>(
        &'a mut self,
        py: Python<'py>,
        i: usize,
        observe: impl FnOnce(&mut [f64]),
    ) -> &'a Bound<'py, PyArray1<f64>> {
        let len = self.len;
        let k = usize::from(self.next[i]);
        self.next[i] ^= 1;
        let slot = &mut self.slots[i][k];
        if slot.as_ref().is_some_and(|made| made.is_free(len)) {
            self.reused += 1;
        } else {
            // Whoever holds the old one keeps it.
            *slot = None;
            self.made += 1;
        }
        let made = slot.get_or_insert_with(|| Made::new(py, len));
        // SAFETY: the array is new, or its one reference is this pool's
        // (checked above), so no object, view or buffer outside reaches
        // its data; it is `len` initialised float64s where it was made.
        // The GIL is held (`py`; the module declares it needs it), so no
        // other thread takes a reference meanwhile.
        observe(unsafe { elements(made.data, len) });
        made.array.bind(py)
    }
}

/// The `len` float64s at `data` (none if `len` is 0, whatever `data` is).
///
/// # Safety
///
/// `data` holds `len` float64s that nothing else reads or writes while
/// the slice lives.
unsafe fn elements<'a>(data: usize, len: usize) -> &'a mut [f64] {
    if len == 0 {
        return &mut [];
    }
    // SAFETY: the caller's.
    unsafe { std::slice::from_raw_parts_mut(data as *mut f64, len) }
}

impl Made {
    /// A new array of `len` float64s, zeroed.
    fn new(py: Python<'_>, len: usize) -> Made {
        // SAFETY: new and ours alone, and zeroed below before any
        // reference to its elements is made.
        let array = unsafe { PyArray1::<f64>::new(py, len, false) };
        // SAFETY: a live numpy array's fields, read as numpy lays them out;
        // its data holds `len` float64s (zero bits are 0.0).
        let (data, descr, flags) = unsafe {
            let a = &*_PyArray_GET_ITEM_DATA(array.as_array_ptr());
            std::ptr::write_bytes(a.data as *mut f64, 0, len);
            (a.data as usize, a.descr as usize, a.flags)
        };
        Made {
            array: array.unbind(),
            data,
            descr,
            flags,
        }
    }

    /// Whether nothing but the pool holds the array, and it is as it was
    /// made: its data where it was, one dimension of `len` float64s
    /// contiguous, no base, its flags as they were (a caller may have made
    /// it read-only), no weak reference.
    fn is_free(&self, len: usize) -> bool {
        let ptr = self.array.as_ptr();
        // SAFETY: the pool's reference keeps the array alive; its fields
        // are read as numpy lays them out, `dimensions` and `strides`
        // holding `nd` entries.
        unsafe {
            if pyo3::ffi::Py_REFCNT(ptr) != 1 {
                return false;
            }
            let a = &*_PyArray_GET_ITEM_DATA(ptr.cast());
            a.data as usize == self.data
                && a.descr as usize == self.descr
                && a.flags == self.flags
                && a.nd == 1
                && *a.dimensions as usize == len
                && *a.strides as usize == std::mem::size_of::<f64>()
                && a.base.is_null()
                && a.weakreflist.is_null()
        }
    }
}
