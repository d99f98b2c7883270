//! Named sets of rigid contacts whose status can change at run time (Crocoddyl's
//! `ContactModelMultiple`), and the view of their forces that residuals read.

use crate::actuation::Actuation;
use crate::error::{MpcError, Result};
use memmo_dynamics::{Contact, ContactData, ContactType, Model};
use std::sync::atomic::{AtomicBool, Ordering};

/// One named contact.
#[derive(Debug)]
pub struct ContactItem {
    /// Name.
    pub name: String,
    /// The rigid contact.
    pub contact: Contact,
    active: AtomicBool,
}

/// A set of named contacts.
#[derive(Debug, Default)]
pub struct ContactModelMultiple {
    items: Vec<ContactItem>,
}

impl ContactModelMultiple {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a contact (active by default).
    pub fn add_contact(&mut self, model: &Model, name: &str, contact: Contact, active: bool) -> Result<()> {
        if self.items.iter().any(|c| c.name == name) {
            return Err(MpcError::InvalidArgument(format!("contact '{name}' already exists")));
        }
        if contact.frame >= model.nframes() {
            return Err(memmo_dynamics::DynamicsError::FrameIndex { index: contact.frame, nframes: model.nframes() }.into());
        }
        if !contact.reference.is_finite() || !contact.gains.iter().all(|g| g.is_finite()) {
            return Err(MpcError::NonFinite { what: format!("contact '{name}'"), index: 0 });
        }
        self.items.push(ContactItem { name: name.into(), contact, active: AtomicBool::new(active) });
        Ok(())
    }

    /// Activates or deactivates a contact.
    pub fn change_contact_status(&self, name: &str, active: bool) -> Result<()> {
        let item = self.items.iter().find(|c| c.name == name).ok_or_else(|| MpcError::UnknownName { kind: "contact", name: name.into() })?;
        item.active.store(active, Ordering::Relaxed);
        Ok(())
    }

    /// All contacts.
    pub fn items(&self) -> &[ContactItem] {
        &self.items
    }

    /// True when the named contact exists and is active.
    pub fn is_active(&self, name: &str) -> bool {
        self.items.iter().any(|c| c.name == name && c.active.load(Ordering::Relaxed))
    }

    /// A bit mask of the active contacts (changes when the active set changes).
    pub fn signature(&self) -> u64 {
        self.items.iter().enumerate().fold(0u64, |s, (i, c)| if c.active.load(Ordering::Relaxed) { s | (1 << (i % 64)) } else { s })
    }

    /// The active contacts and their names.
    pub fn active(&self) -> (Vec<Contact>, Vec<String>) {
        let mut cs = Vec::new();
        let mut names = Vec::new();
        for c in &self.items {
            if c.active.load(Ordering::Relaxed) {
                cs.push(c.contact.clone());
                names.push(c.name.clone());
            }
        }
        (cs, names)
    }

    /// Total dimension of the active contacts.
    pub fn nc(&self) -> usize {
        self.items.iter().filter(|c| c.active.load(Ordering::Relaxed)).map(|c| c.contact.kind.dim()).sum()
    }
}

/// Contact state of a knot: the active set, the solution and its derivatives.
#[derive(Clone, Debug)]
pub struct ActiveContacts {
    /// Active contacts.
    pub contacts: Vec<Contact>,
    /// Their names.
    pub names: Vec<String>,
    /// Signature of the active set the buffers were built for.
    pub signature: u64,
    /// Contact dynamics workspace and results.
    pub data: ContactData,
}

impl ActiveContacts {
    /// Buffers for the current active set.
    pub fn new(model: &Model, set: &ContactModelMultiple) -> Self {
        let (contacts, names) = set.active();
        let data = ContactData::new(model, &contacts);
        Self { contacts, names, signature: set.signature(), data }
    }

    /// Rebuilds the buffers when the active set changed (the only allocation, outside the
    /// steady state).
    pub fn sync(&mut self, model: &Model, set: &ContactModelMultiple) {
        if self.signature != set.signature() {
            *self = Self::new(model, set);
        }
    }
}

/// What residuals read about the contacts of a knot.
#[derive(Clone, Copy)]
pub struct ContactsView<'a> {
    /// Active contacts, their names and results.
    pub active: &'a ActiveContacts,
    /// Actuation (for force derivatives w.r.t. u).
    pub actuation: Actuation,
}

impl ContactsView<'_> {
    /// Row offset, dimension and kind of the active contact on `frame` (Crocoddyl identifies
    /// contacts by frame).
    pub fn find(&self, frame: usize) -> Option<(usize, usize, ContactType)> {
        let i = self.active.contacts.iter().position(|c| c.frame == frame)?;
        let c = &self.active.contacts[i];
        Some((self.active.data.offsets[i], c.kind.dim(), c.kind))
    }
}
