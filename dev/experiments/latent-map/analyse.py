import json, numpy as np
def load(f, src):
    R=[json.loads(l) for l in open(f)]
    cnt={}
    for r in R:
        cnt[r['table']]=cnt.get(r['table'],-1)+1; r['i']=cnt[r['table']]; r['src']=src
    return R
val=load('/tmp/lx/real-val.jsonl','real')+load('/tmp/lx/so3-val.jsonl','gen')
test=load('/tmp/lx/real-test.jsonl','real')+load('/tmp/lx/so3-test.jsonl','gen')
def auroc(score, y):
    score=np.asarray(score); y=np.asarray(y,bool)
    if y.all() or (~y).all(): return float('nan')
    order=np.argsort(score,kind='mergesort'); r=np.empty(len(score)); r[order]=np.arange(1,len(score)+1)
    n1=y.sum(); n0=(~y).sum(); return (r[y].sum()-n1*(n1+1)/2)/(n1*n0)
def feats(R, sig=True):
    L=np.array([r['latent'] for r in R],float); L/=np.linalg.norm(L,axis=1,keepdims=True)+1e-12
    if sig:
        S=np.array([[r['quality']['seam_gap'],r['quality']['density_cv'],r['quality']['missing_ratio_estimate'],r['quality']['coarse_fine_consistency'],r['reach']] for r in R])
        L=np.c_[L,S]
    return L
yv=np.array([sum(r['answer'])>sum(r['copy']) for r in val],float); yt=np.array([sum(r['answer'])>sum(r['copy']) for r in test],float)
gv=np.log(np.array([r['completed_gt_to_pre'] for r in val])+1e-5); gt=np.log(np.array([r['completed_gt_to_pre'] for r in test])+1e-5)
Xv=feats(val); Xt=feats(test)
mu,sd=Xv.mean(0),Xv.std(0)+1e-9; Xv=(Xv-mu)/sd; Xt=(Xt-mu)/sd
def logit(X,y,l2):
    w=np.zeros(X.shape[1]); b=0.0
    for it in range(1500):
        p=1/(1+np.exp(-(X@w+b))); g=p-y
        w-=0.1*(X.T@g/len(y)+l2*w); b-=0.1*g.mean()
    return w,b
def ridge(X,y,l2):
    Xb=np.c_[X,np.ones(len(X))]; I=np.eye(Xb.shape[1]); I[-1,-1]=0
    return np.linalg.solve(Xb.T@Xb+l2*len(y)*I, Xb.T@y)
tabs=lambda R: sorted(set((r['src'],r['table']) for r in R))
print('val worse', yv.sum(), 'of', len(yv), ' test worse', yt.sum(), 'of', len(yt))
for l2 in (1e-3, 1e-2, 1e-1):
    w,b=logit(Xv,yv,l2); st=Xt@w+b
    print('logit l2', l2, 'test pooled AUROC %.3f'%auroc(st,yt), ' '.join('%s:%s %.2f(%d)'%(s[0],s[1][:12],auroc(st[m],yt[m]),yt[m].sum()) for s in tabs(test) for m in [np.array([(r['src'],r['table'])==s for r in test])]))
for l2 in (1e-3, 1e-2, 1e-1, 1.0):
    w=ridge(Xv,gv,l2); pv=np.c_[Xv,np.ones(len(Xv))]@w; pt=np.c_[Xt,np.ones(len(Xt))]@w
    res=gv-pv; lo,hi=np.quantile(res,[0.1,0.9]); cov=(gt-pt>=lo)&(gt-pt<=hi)
    # val in-sample coverage per table too
    covv=(res>=lo)&(res<=hi)
    wid=np.median(np.exp(pt+hi)-np.exp(pt+lo))
    print('ridge l2', l2, 'test pooled cov %.2f width %.4f'%(cov.mean(),wid), ' '.join('%s:%s %.2f'%(s[0],s[1][:14],cov[m].mean()) for s in tabs(test) for m in [np.array([(r['src'],r['table'])==s for r in test])]))
print('--- out-of-fold residual quantiles')
gid=np.array([hash((r['src'],r['i']))%5 for r in val])
for l2 in (0.3,1.0,3.0):
    res=np.zeros(len(gv))
    for f in range(5):
        m=gid==f; w=ridge(Xv[~m],gv[~m],l2); res[m]=gv[m]-np.c_[Xv[m],np.ones(m.sum())]@w
    w=ridge(Xv,gv,l2); pt=np.c_[Xt,np.ones(len(Xt))]@w
    for q in ((0.1,0.9),(0.08,0.92)):
        lo,hi=np.quantile(res,q); cov=(gt-pt>=lo)&(gt-pt<=hi); wid=np.median(np.exp(pt+hi)-np.exp(pt+lo))
        print('ridge l2', l2, q, 'test pooled cov %.2f width %.4f'%(cov.mean(),wid), ' '.join('%s:%s %.2f'%(s[0],s[1][:14],cov[m].mean()) for s in tabs(test) for m in [np.array([(r['src'],r['table'])==s for r in test])]))
# the current map for comparison (signals only, residual quantiles)
S=lambda R: np.array([[r['quality']['seam_gap'],r['quality']['density_cv'],r['quality']['missing_ratio_estimate'],r['quality']['coarse_fine_consistency']] for r in R])
Sv,St=S(val),S(test); m_,s_=Sv.mean(0),Sv.std(0); Sv=(Sv-m_)/s_; St=(St-m_)/s_
w=ridge(Sv,gv,1e-3); res=gv-np.c_[Sv,np.ones(len(Sv))]@w; lo,hi=np.quantile(res,[0.1,0.9]); pt=np.c_[St,np.ones(len(St))]@w
cov=(gt-pt>=lo)&(gt-pt<=hi); print('signals map: test pooled cov %.2f width %.4f'%(cov.mean(),np.median(np.exp(pt+hi)-np.exp(pt+lo))), ' '.join('%s:%s %.2f'%(s[0],s[1][:14],cov[m].mean()) for s in tabs(test) for m in [np.array([(r['src'],r['table'])==s for r in test])]))
print('constant width', np.exp(np.quantile(gv,0.9))-np.exp(np.quantile(gv,0.1)))
